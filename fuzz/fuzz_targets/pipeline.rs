//! The whole chain on small arbitrary clips: a Y4M stream built from the
//! input (W and H 1..=64, every chroma layout and depth 8..=16, 0..=5
//! frames, each preset and each forced method, scale 2..=4) is read,
//! upscaled by the engine and written to memory, and the output must be a
//! whole stream of the same number of frames at the scaled size.
#![no_main]

mod shared;

use std::io::Cursor;
use std::sync::{Arc, Mutex};

use flowsr::engine::{Config, Engine, Preset};
use flowsr::interp::Method;
use flowsr::io::y4m::{Y4mReader, Y4mWriter, colorspace_tag};
use flowsr::io::{Sink, Source};
use flowsr::{Chroma, Limits, PixelFormat};
use libfuzzer_sys::fuzz_target;
use shared::Shared;

fuzz_target!(|data: &[u8]| {
    if data.len() < 7 {
        return;
    }
    let (head, pixels) = data.split_at(7);
    let width = head[0] as usize % 64 + 1;
    let height = head[1] as usize % 64 + 1;
    let chroma = [Chroma::C420, Chroma::C422, Chroma::C444, Chroma::Mono][head[2] as usize % 4];
    let depth = 8 + head[3] % 9;
    let frames = head[4] as usize % 6;
    let preset = [Preset::Fast, Preset::Balanced, Preset::Quality][head[5] as usize % 3];
    let interp = [
        None,
        Some(Method::Nearest),
        Some(Method::Bilinear),
        Some(Method::Bicubic),
        Some(Method::Lanczos3),
    ][(head[5] / 3) as usize % 5];
    let scale = 2 + head[6] as usize % 3;

    let format = PixelFormat::new(chroma, depth).unwrap();
    let frame_bytes = format.frame_bytes(width, height).unwrap();
    let mut stream = format!(
        "YUV4MPEG2 W{width} H{height} F25:1 C{}\n",
        colorspace_tag(format)
    )
    .into_bytes();
    let mut fill = pixels.iter().copied().cycle();
    for _ in 0..frames {
        stream.extend_from_slice(b"FRAME\n");
        if pixels.is_empty() {
            stream.resize(stream.len() + frame_bytes, 0);
        } else {
            stream.extend((0..frame_bytes).map(|_| fill.next().unwrap()));
        }
    }

    let mut reader = Y4mReader::new(Box::new(Cursor::new(stream)), Limits::default())
        .expect("a stream made to the format");
    let info = reader.info().clone();
    let out_info = info.with_size(width * scale, height * scale);
    let config = Config::new(scale).with_preset(preset).with_interp(interp);
    let engine = Engine::new(config.strategy().unwrap());
    let out = Arc::new(Mutex::new(Vec::new()));
    let mut writer =
        Y4mWriter::new(Box::new(Shared(out.clone())), &out_info, "fuzz".into()).unwrap();
    let mut written = 0;
    let input = std::iter::from_fn(|| reader.read_frame().unwrap().map(Ok));
    for f in engine.process(input) {
        let f = f.unwrap();
        assert_eq!(f.meta.index, written as u64, "frames in order");
        writer.write_frame(&f).unwrap();
        written += 1;
    }
    writer.finish().unwrap();
    assert_eq!(written, frames);

    let bytes = out.lock().unwrap().clone();
    let mut back = Y4mReader::new(Box::new(Cursor::new(bytes)), Limits::default()).unwrap();
    assert_eq!(back.info().width, width * scale);
    assert_eq!(back.info().height, height * scale);
    assert_eq!(back.info().format, format);
    let mut n = 0;
    while let Some(f) = back.read_frame().expect("our own output is whole") {
        let max = format.max_value();
        assert!(
            f.planes
                .iter()
                .all(|p| p.data().iter().all(|&v| (0.0..=max).contains(&v)))
        );
        n += 1;
    }
    assert_eq!(n, frames);
});

//! Arbitrary bytes into the Y4M reader. Beyond "no panic": every frame read
//! has the stream's size and format, and writing the frames back and reading
//! them again gives the same stream (samples clamped to the depth's range).
#![no_main]

mod shared;

use std::io::Cursor;
use std::sync::{Arc, Mutex};

use flowsr::io::y4m::{Y4mReader, Y4mWriter};
use flowsr::io::{Sink, Source};
use flowsr::{Frame, Limits};
use libfuzzer_sys::fuzz_target;
use shared::Shared;

/// Small limits so a header cannot ask for a frame too big to fuzz quickly.
const LIMITS: Limits = Limits {
    max_input_pixels: 1 << 16,
    max_output_pixels: 1 << 18,
};

fn read_all(bytes: Vec<u8>) -> Option<(Y4mReader, Vec<Frame>, bool)> {
    let mut r = Y4mReader::new(Box::new(Cursor::new(bytes)), LIMITS).ok()?;
    let mut frames = Vec::new();
    let clean = loop {
        match r.read_frame() {
            Ok(Some(f)) => frames.push(f),
            Ok(None) => break true,
            Err(_) => break false,
        }
        if frames.len() == 16 {
            break true;
        }
    };
    Some((r, frames, clean))
}

fuzz_target!(|data: &[u8]| {
    let Some((reader, frames, _)) = read_all(data.to_vec()) else {
        return;
    };
    let info = reader.info().clone();
    assert!(info.width > 0 && info.height > 0);
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f.meta.index, k as u64);
        assert_eq!(
            (f.width, f.height, f.format),
            (info.width, info.height, info.format)
        );
        let sizes = info.format.plane_sizes(info.width, info.height);
        assert_eq!(f.planes.len(), sizes.len());
        for (p, (w, h)) in f.planes.iter().zip(sizes) {
            assert_eq!((p.width(), p.height()), (w, h));
        }
    }

    let out = Arc::new(Mutex::new(Vec::new()));
    let mut w = Y4mWriter::new(Box::new(Shared(out.clone())), &info, "fuzz".into())
        .expect("header of a stream just read");
    for f in &frames {
        w.write_frame(f)
            .expect("a frame of the stream's own format");
    }
    w.finish().unwrap();
    let bytes = out.lock().unwrap().clone();
    let (again, back, clean) = read_all(bytes).expect("our own output parses");
    assert!(clean, "our own output ends cleanly");
    assert_eq!(again.info().width, info.width);
    assert_eq!(again.info().height, info.height);
    assert_eq!(again.info().format, info.format);
    assert_eq!(back.len(), frames.len());
    let max = info.format.max_value();
    for (a, b) in frames.iter().zip(&back) {
        for (pa, pb) in a.planes.iter().zip(&b.planes) {
            for (&x, &y) in pa.data().iter().zip(pb.data()) {
                assert_eq!(x.min(max), y);
            }
        }
    }
});

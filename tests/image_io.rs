//! Image input and output through the library API: stills, numbered
//! sequences, bit depths, grey, and RGB round trips.

mod common;

use std::fs;
use std::path::Path;

use common::temp_dir;

use flowsr::io::color::RgbToYuv;
use flowsr::io::{ColorInfo, ColorRange, Matrix, StreamInfo, open_sink, open_source};
use flowsr::{Chroma, Error, Frame, FrameMeta, Limits, PixelFormat, Plane};
use image::{GrayImage, ImageBuffer, Luma, Rgb, RgbImage, Rgba, RgbaImage};

const FULL601: ColorInfo = ColorInfo {
    matrix: Matrix::Bt601,
    range: ColorRange::Full,
};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn info_for(format: PixelFormat, width: usize, height: usize, color: ColorInfo) -> StreamInfo {
    let mut info = StreamInfo::new(width, height, format);
    info.frame_rate = Some((25, 1));
    info.color = color;
    info
}

fn grey_png(path: &Path, w: u32, h: u32, value: u8) {
    GrayImage::from_pixel(w, h, Luma([value]))
        .save(path)
        .unwrap();
}

#[test]
fn still_is_one_frame_with_jfif_codes() {
    let dir = temp_dir("still");
    let path = dir.join("photo.png");
    let mut img = RgbImage::from_pixel(5, 3, Rgb([128, 128, 128]));
    img.put_pixel(0, 0, Rgb([255, 0, 0]));
    img.put_pixel(1, 0, Rgb([255, 255, 255]));
    img.put_pixel(2, 0, Rgb([0, 0, 0]));
    img.save(&path).unwrap();

    let mut src = open_source(s(&path), Limits::default()).unwrap();
    let info = src.info().clone();
    assert_eq!((info.width, info.height), (5, 3));
    assert_eq!(info.format, PixelFormat::new(Chroma::C444, 8).unwrap());
    assert_eq!(info.frame_count, Some(1));
    assert_eq!(info.frame_rate, Some((25, 1)));
    assert_eq!(info.color, FULL601);
    assert_eq!(
        info.y4m_tokens,
        [
            "W5",
            "H3",
            "F25:1",
            "Ip",
            "A1:1",
            "C444",
            "XCOLORRANGE=FULL"
        ]
    );

    let f = src.read_frame().unwrap().unwrap();
    assert_eq!(
        f.meta,
        FrameMeta {
            index: 0,
            pts: Some(0)
        }
    );
    assert_eq!((f.width, f.height, f.format), (5, 3, info.format));
    let px = |x, y| [0, 1, 2].map(|i| f.planes[i].get(x, y));
    assert_eq!(px(0, 0), [76.0, 85.0, 255.0]);
    assert_eq!(px(1, 0), [255.0, 128.0, 128.0]);
    assert_eq!(px(2, 0), [0.0, 128.0, 128.0]);
    assert_eq!(px(4, 2), [128.0, 128.0, 128.0]);
    assert!(src.read_frame().unwrap().is_none());
    assert!(src.read_frame().unwrap().is_none());
}

#[test]
fn sequence_starts_at_smallest_index_and_stops_at_gap() {
    let dir = temp_dir("seq");
    for i in [3u8, 4, 5, 6, 8, 9] {
        grey_png(&dir.join(format!("f_{i:05}.png")), 4, 2, i * 10);
    }
    // Not matches of f_%05d.png: wrong padding, other prefix or extension.
    grey_png(&dir.join("f_0002.png"), 4, 2, 1);
    grey_png(&dir.join("g_00001.png"), 4, 2, 1);
    fs::write(dir.join("f_00001.txt"), b"x").unwrap();

    let pattern = dir.join("f_%05d.png");
    let mut src = open_source(s(&pattern), Limits::default()).unwrap();
    assert_eq!(src.info().frame_count, Some(4));
    let mut seen = Vec::new();
    while let Some(f) = src.read_frame().unwrap() {
        seen.push((f.meta.index, f.meta.pts, f.luma().get(0, 0)));
    }
    assert_eq!(
        seen,
        [
            (0, Some(0), 30.0),
            (1, Some(1), 40.0),
            (2, Some(2), 50.0),
            (3, Some(3), 60.0)
        ]
    );
}

#[test]
fn size_change_mid_sequence_is_an_error() {
    let dir = temp_dir("change");
    grey_png(&dir.join("a1.png"), 4, 4, 0);
    grey_png(&dir.join("a2.png"), 5, 5, 0);
    let mut src = open_source(s(&dir.join("a%d.png")), Limits::default()).unwrap();
    assert_eq!(src.info().frame_count, Some(2));
    assert!(src.read_frame().unwrap().is_some());
    match src.read_frame() {
        Err(Error::FrameChange { index, reason }) => {
            assert_eq!(index, 1);
            assert!(reason.contains("5x5") && reason.contains("4x4"), "{reason}");
        }
        other => panic!("expected FrameChange, got {other:?}"),
    }
}

#[test]
fn colour_kind_change_mid_sequence_is_an_error() {
    let dir = temp_dir("kind");
    grey_png(&dir.join("a1.png"), 4, 4, 0);
    RgbImage::new(4, 4).save(dir.join("a2.png")).unwrap();
    let mut src = open_source(s(&dir.join("a%d.png")), Limits::default()).unwrap();
    assert!(src.read_frame().unwrap().is_some());
    assert!(matches!(
        src.read_frame(),
        Err(Error::FrameChange { index: 1, .. })
    ));
}

#[test]
fn sixteen_bit_png_keeps_sixteen_bits() {
    let dir = temp_dir("16bit");
    let path = dir.join("deep.png");
    let rgb = [1000u16, 40000, 65535];
    ImageBuffer::<Rgb<u16>, _>::from_pixel(3, 2, Rgb(rgb))
        .save(&path)
        .unwrap();
    let mut src = open_source(s(&path), Limits::default()).unwrap();
    let info = src.info().clone();
    assert_eq!(info.format, PixelFormat::new(Chroma::C444, 16).unwrap());
    assert!(info.y4m_tokens.contains(&"C444p16".to_string()));
    let f = src.read_frame().unwrap().unwrap();
    let want = RgbToYuv::new(16, 16, FULL601).convert(1000.0, 40000.0, 65535.0);
    for (p, w) in f.planes.iter().zip(want) {
        assert_eq!(p.get(2, 1), w.round());
    }
    // Not a multiple of 257: the low byte survived.
    assert_ne!(f.luma().get(0, 0) % 257.0, 0.0);

    // And back: a 16-bit PNG within one code.
    let out = dir.join("out.png");
    let mut sink = open_sink(s(&out), &info).unwrap();
    sink.write_frame(&f).unwrap();
    sink.finish().unwrap();
    let back = image::open(&out).unwrap().into_rgb16();
    let _ = image::open(&out)
        .unwrap()
        .as_rgb16()
        .expect("16-bit RGB PNG");
    for (a, b) in back.get_pixel(1, 1).0.iter().zip(rgb) {
        assert!(a.abs_diff(b) <= 1, "{a} vs {b}");
    }
}

#[test]
fn grey_becomes_mono_at_its_depth() {
    let dir = temp_dir("grey");
    let path = dir.join("g.png");
    let mut img = GrayImage::new(3, 2);
    img.put_pixel(1, 1, Luma([77]));
    img.save(&path).unwrap();
    let mut src = open_source(s(&path), Limits::default()).unwrap();
    assert_eq!(
        src.info().format,
        PixelFormat::new(Chroma::Mono, 8).unwrap()
    );
    assert!(src.info().y4m_tokens.contains(&"Cmono".to_string()));
    let f = src.read_frame().unwrap().unwrap();
    assert_eq!(f.planes.len(), 1);
    assert_eq!(f.luma().get(1, 1), 77.0);
    assert_eq!(f.luma().get(0, 0), 0.0);

    let path16 = dir.join("g16.png");
    ImageBuffer::<Luma<u16>, _>::from_pixel(2, 2, Luma([12345u16]))
        .save(&path16)
        .unwrap();
    let mut src = open_source(s(&path16), Limits::default()).unwrap();
    assert_eq!(
        src.info().format,
        PixelFormat::new(Chroma::Mono, 16).unwrap()
    );
    assert!(src.info().y4m_tokens.contains(&"Cmono16".to_string()));
    assert_eq!(src.read_frame().unwrap().unwrap().luma().get(1, 0), 12345.0);
}

#[test]
fn alpha_is_dropped() {
    let dir = temp_dir("alpha");
    let path = dir.join("a.png");
    RgbaImage::from_pixel(2, 2, Rgba([255, 0, 0, 7]))
        .save(&path)
        .unwrap();
    let mut src = open_source(s(&path), Limits::default()).unwrap();
    assert_eq!(src.info().format.chroma(), Chroma::C444);
    let f = src.read_frame().unwrap().unwrap();
    assert_eq!(f.planes.len(), 3);
    assert_eq!(
        [0, 1, 2].map(|i| f.planes[i].get(1, 1)),
        [76.0, 85.0, 255.0]
    );
}

#[test]
fn jpeg_still_is_read() {
    let dir = temp_dir("jpeg");
    let path = dir.join("x.jpg");
    RgbImage::from_pixel(16, 8, Rgb([200, 100, 50]))
        .save(&path)
        .unwrap();
    let mut src = open_source(s(&path), Limits::default()).unwrap();
    assert_eq!((src.info().width, src.info().height), (16, 8));
    let f = src.read_frame().unwrap().unwrap();
    let want = RgbToYuv::new(8, 8, FULL601).convert(200.0, 100.0, 50.0);
    for (p, w) in f.planes.iter().zip(want) {
        assert!((p.get(5, 5) - w).abs() <= 3.0, "{} vs {w}", p.get(5, 5));
    }
}

#[test]
fn limits_are_checked_before_decoding() {
    let dir = temp_dir("limits");
    let path = dir.join("big.png");
    grey_png(&path, 5, 3, 0);
    let limits = Limits {
        max_input_pixels: 14,
        ..Limits::default()
    };
    assert!(matches!(
        open_source(s(&path), limits),
        Err(Error::TooLarge {
            width: 5,
            height: 3,
            ..
        })
    ));
}

/// The first frame of the committed sample (carphone, 176x144 4:2:0,
/// limited range) as a real photo.
fn photo_frame() -> Frame {
    let f420 = PixelFormat::new(Chroma::C420, 8).unwrap();
    let (w, h) = (176, 144);
    let sizes = f420.plane_sizes(w, h);
    let bytes = fs::read(common::sample_path())
        .unwrap_or_else(|e| panic!("{}: {e}", common::sample_path().display()));
    let header_end = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
    let frame_start = header_end + b"FRAME\n".len();
    assert_eq!(&bytes[header_end..frame_start], b"FRAME\n");
    let mut at = frame_start;
    let planes = sizes
        .iter()
        .map(|&(pw, ph)| {
            let data = bytes[at..at + pw * ph].iter().map(|&b| b as f32).collect();
            at += pw * ph;
            Plane::from_vec(pw, ph, data)
        })
        .collect();
    Frame::from_planes(f420, w, h, planes, FrameMeta::default()).unwrap()
}

#[test]
fn yuv420_frame_becomes_rgb_png_of_luma_size() {
    let dir = temp_dir("420");
    // Odd size; flat 709 limited-range red: Y 63, Cb 102, Cr 240.
    let f420 = PixelFormat::new(Chroma::C420, 8).unwrap();
    let planes = vec![
        Plane::filled(7, 5, 63.0),
        Plane::filled(4, 3, 102.0),
        Plane::filled(4, 3, 240.0),
    ];
    let frame = Frame::from_planes(f420, 7, 5, planes, FrameMeta::default()).unwrap();
    let lim709 = ColorInfo {
        matrix: Matrix::Bt709,
        range: ColorRange::Limited,
    };
    let out = dir.join("red.png");
    let mut sink = open_sink(s(&out), &info_for(f420, 7, 5, lim709)).unwrap();
    sink.write_frame(&frame).unwrap();
    sink.finish().unwrap();
    let img = image::open(&out).unwrap();
    let img = img.as_rgb8().expect("8-bit RGB PNG");
    assert_eq!(img.dimensions(), (7, 5));
    for p in img.pixels() {
        let want = [255u8, 0, 0];
        assert!(
            p.0.iter().zip(want).all(|(a, b)| a.abs_diff(b) <= 1),
            "{p:?}"
        );
    }

    // A real picture: right size, and not flat.
    let photo = photo_frame();
    let out = dir.join("photo.png");
    let info = info_for(
        photo.format,
        176,
        144,
        ColorInfo::guess_for_video(144, None),
    );
    let mut sink = open_sink(s(&out), &info).unwrap();
    sink.write_frame(&photo).unwrap();
    sink.finish().unwrap();
    let img = image::open(&out).unwrap().into_rgb8();
    assert_eq!(img.dimensions(), (176, 144));
    let reds: std::collections::HashSet<u8> = img.pixels().map(|p| p.0[0]).collect();
    assert!(reds.len() > 50, "{} distinct red values", reds.len());
}

#[test]
fn png_to_yuv444_to_png_is_within_one_code() {
    let dir = temp_dir("roundtrip");
    // A photo-like RGB PNG: the carphone frame converted by the sink.
    let photo = photo_frame();
    let original = dir.join("original.png");
    let info = info_for(
        photo.format,
        176,
        144,
        ColorInfo::guess_for_video(144, None),
    );
    let mut sink = open_sink(s(&original), &info).unwrap();
    sink.write_frame(&photo).unwrap();
    sink.finish().unwrap();

    let mut src = open_source(s(&original), Limits::default()).unwrap();
    let info = src.info().clone();
    let frame = src.read_frame().unwrap().unwrap();
    let copy = dir.join("copy.png");
    let mut sink = open_sink(s(&copy), &info).unwrap();
    sink.write_frame(&frame).unwrap();
    sink.finish().unwrap();

    let a = image::open(&original).unwrap().into_rgb8();
    let b = image::open(&copy).unwrap().into_rgb8();
    assert_eq!(a.dimensions(), b.dimensions());
    let mut worst = 0;
    let mut differ = 0;
    for (pa, pb) in a.pixels().zip(b.pixels()) {
        for (x, y) in pa.0.iter().zip(pb.0) {
            worst = worst.max(x.abs_diff(y));
            differ += usize::from(*x != y);
        }
    }
    assert!(worst <= 1, "largest difference {worst} codes");
    eprintln!("{differ} of {} samples differ by 1", 176 * 144 * 3);
}

#[test]
fn sequence_output_is_numbered_from_one() {
    let dir = temp_dir("seqout");
    let mono = PixelFormat::new(Chroma::Mono, 8).unwrap();
    let mut sink = open_sink(s(&dir.join("out_%03d.png")), &info_for(mono, 2, 2, FULL601)).unwrap();
    for i in 0..3u64 {
        let plane = Plane::filled(2, 2, 10.0 * i as f32);
        let meta = FrameMeta {
            index: i,
            pts: Some(i as i64),
        };
        sink.write_frame(&Frame::from_planes(mono, 2, 2, vec![plane], meta).unwrap())
            .unwrap();
    }
    sink.finish().unwrap();
    let mut names: Vec<String> = fs::read_dir(&*dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, ["out_001.png", "out_002.png", "out_003.png"]);
    let third = image::open(dir.join("out_003.png")).unwrap();
    assert_eq!(third.as_luma8().expect("grey PNG").get_pixel(1, 1).0, [20]);
}

#[test]
fn jpeg_output_is_refused_at_create() {
    let dir = temp_dir("jpgout");
    let mono = PixelFormat::new(Chroma::Mono, 8).unwrap();
    let out = dir.join("out.jpg");
    match open_sink(s(&out), &info_for(mono, 2, 2, FULL601)) {
        Err(e @ Error::Unsupported(_)) => assert!(e.to_string().contains("PNG"), "{e}"),
        Err(e) => panic!("wrong error {e:?}"),
        Ok(_) => panic!("a .jpg output was accepted"),
    }
    assert!(!out.exists());
}

#[test]
fn second_frame_to_plain_file_is_an_error() {
    let dir = temp_dir("plain");
    let mono = PixelFormat::new(Chroma::Mono, 8).unwrap();
    let frame = Frame::new(mono, 2, 2, FrameMeta::default());
    let mut sink = open_sink(s(&dir.join("one.png")), &info_for(mono, 2, 2, FULL601)).unwrap();
    sink.write_frame(&frame).unwrap();
    let err = sink.write_frame(&frame).unwrap_err().to_string();
    assert!(err.contains("%05d"), "{err}");
    assert!(dir.join("one.png").exists());
}

#[test]
fn missing_output_directory_fails_at_create() {
    let dir = temp_dir("nodir");
    let mono = PixelFormat::new(Chroma::Mono, 8).unwrap();
    let out = dir.join("not-there").join("f_%05d.png");
    let err = open_sink(s(&out), &info_for(mono, 2, 2, FULL601))
        .err()
        .expect("create must fail");
    assert!(err.to_string().contains("not-there"), "{err}");
}

#[test]
fn missing_pattern_names_the_pattern() {
    let dir = temp_dir("nomatch");
    grey_png(&dir.join("other_0001.png"), 2, 2, 0);
    let pattern = dir.join("none_%04d.png");
    let err = open_source(s(&pattern), Limits::default())
        .err()
        .expect("no file matches");
    assert!(err.to_string().contains(s(&pattern)), "{err}");
}

//! The binary with images and with `flowsr metrics`.

mod common;

use common::*;
use std::path::{Path, PathBuf};

#[test]
fn still_image_in_and_out() {
    let dir = temp_dir("still");
    let src = dir.join("photo.png");
    // A real picture: the sample's first luma frame as RGB.
    let y4m = sample(1);
    let (y, _, _) = sample_planes(&y4m.frames[0]);
    let img = image::RgbImage::from_fn(176, 144, |x, yy| {
        let v = y[(yy * 176 + x) as usize];
        image::Rgb([v, v / 2 + 60, 255 - v])
    });
    img.save(&src).unwrap();
    let out_path = dir.join("photo_x2.png");
    let out = bin().arg("-q").arg(&src).arg(&out_path).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let got = image::open(&out_path).unwrap().to_rgb8();
    assert_eq!(got.dimensions(), (352, 288));
    // Smooth regions keep their colour: compare a downsampled pixel.
    let a = img.get_pixel(88, 72);
    let b = got.get_pixel(177, 145);
    for c in 0..3 {
        assert!((a[c] as i32 - b[c] as i32).abs() <= 40, "{a:?} vs {b:?}");
    }
}

/// Upscales the 3-frame tiny clip into the PNG `pattern`; returns the
/// files, named by `name(k)` for k = 1..=3.
fn tiny_as_pngs(pattern: &Path, name: impl Fn(usize) -> PathBuf) -> Vec<PathBuf> {
    let tiny = root().join("tests/data/tiny.y4m");
    let out = bin().arg("-q").arg(&tiny).arg(pattern).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    (1..=3).map(name).collect()
}

#[test]
fn y4m_to_sequence_and_back() {
    let dir = temp_dir("seq");
    let pattern = dir.join("f_%03d.png");
    for p in tiny_as_pngs(&pattern, |k| dir.join(format!("f_{k:03}.png"))) {
        assert_eq!(image::image_dimensions(&p).unwrap(), (96, 64), "{p:?}");
    }
    assert!(!dir.join("f_004.png").exists());
    // And the sequence back to Y4M: 3 frames at 2x again, 4:4:4.
    let back = bin().arg("-q").arg(&pattern).arg("-").output().unwrap();
    assert!(back.status.success(), "{}", stderr(&back));
    let got = parse(&back.stdout, frame_bytes(192, 128, 192, 128, 1));
    assert_eq!(got.frames.len(), 3);
    assert_eq!(got.tag('C'), Some("444"));
}

#[test]
fn metrics_command() {
    let dir = temp_dir("metrics");
    let a = dir.join("a.y4m");
    let b = dir.join("b.y4m");
    let c = dir.join("c.y4m");
    std::fs::write(&a, sample(3).to_bytes()).unwrap();
    // b: the same frames with luma brightened by one code.
    let mut s = sample(3);
    for f in &mut s.frames {
        for v in &mut f[..176 * 144] {
            *v = v.saturating_add(1);
        }
    }
    std::fs::write(&b, s.to_bytes()).unwrap();
    std::fs::write(&c, sample(2).to_bytes()).unwrap();
    let out = bin().arg("metrics").arg(&a).arg(&b).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    // Every cropped luma sample differs by exactly 1 unless it was 255.
    let psnr: f64 = text
        .split("psnr_y=")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no psnr_y in {text}"));
    assert!((psnr - 48.13).abs() < 0.2, "{text}");
    assert!(text.contains("frames=3"), "{text}");
    // Identical chroma: capped at 60 dB as libvmaf does, never `inf`.
    assert!(text.contains("U      60.000"), "{text}");
    assert!(!text.contains("inf"), "{text}");
    let mism = bin().arg("metrics").arg(&a).arg(&c).output().unwrap();
    assert_clean_failure(&mism, "frame count differs");
}

#[test]
fn a_pattern_written_over_its_own_input_is_refused() {
    let dir = temp_dir("inplace");
    let pattern = dir.join("%05d.png");
    let files = tiny_as_pngs(&pattern, |k| dir.join(format!("{k:05}.png")));
    let before: Vec<_> = files.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let p = pattern.to_str().unwrap();
    // The same pattern, another spelling of it, and a pattern whose files
    // include a hard link to one input.
    let other = dir.join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::hard_link(&files[1], other.join("out_2.png")).unwrap();
    let spelled = format!("{}/./%05d.png", dir.display());
    let linked = format!("{}/out_%d.png", other.display());
    for output in [p, spelled.as_str(), linked.as_str()] {
        let o = bin()
            .args(["--interp", "lanczos", p, output])
            .output()
            .unwrap();
        assert_clean_failure(&o, "refusing to overwrite");
        let after: Vec<_> = files.iter().map(|p| std::fs::read(p).unwrap()).collect();
        assert!(after == before, "{output}: inputs changed");
    }
    // A single still written onto itself.
    let o = bin()
        .args(["--interp", "lanczos"])
        .arg(&files[0])
        .arg(&files[0])
        .output()
        .unwrap();
    assert_clean_failure(&o, "refusing to overwrite");
    assert_eq!(std::fs::read(&files[0]).unwrap(), before[0]);
}

#[test]
fn eval_scores_stay_finite_when_a_frame_is_reproduced_exactly() {
    let dir = temp_dir("evalcap");
    let clip = dir.join("black.y4m");
    let mut s = sample(3);
    // A black frame: every method reproduces it exactly.
    for v in s.frames[1].iter_mut() {
        *v = 16;
    }
    std::fs::write(&clip, s.to_bytes()).unwrap();
    let out = bin()
        .args(["eval", "--only", "bicubic,lanczos"])
        .arg(&clip)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("capped at 60 dB"), "{text}");
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("bicubic") || l.starts_with("lanczos"))
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    for r in rows {
        let psnr: f64 = r.split_whitespace().nth(1).unwrap().parse().unwrap();
        // (60 + two real frames near 30 dB) / 3: finite and below the cap.
        assert!(psnr.is_finite() && psnr > 30.0 && psnr < 60.0, "{r}");
    }
}

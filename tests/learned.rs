//! Learned filters end to end: `flowsr train` on frames of the committed
//! sample (so it runs without ../shared), the file format through the
//! CLI, `--interp learned` with the built-in and a trained set, and the
//! errors a user can hit.

mod common;

use std::sync::Arc;

use flowsr::engine::{Config, Preset, Tuning};
use flowsr::eval::{degrade, score, upscale_all};
use flowsr::interp::{Grid, Method, upscale_frame};
use flowsr::learned::{Learned, Stage, format, shipped};
use flowsr::observe::Blur;
use flowsr::reconstruct::Upscaler;

use common::{assert_clean_failure, bin, sample, sample_frame, temp_dir};

/// The first `n` sample frames as a Y4M file in `dir`.
fn frames_file(dir: &std::path::Path, n: usize) -> std::path::PathBuf {
    let path = dir.join("train.y4m");
    std::fs::write(&path, sample(n).to_bytes()).unwrap();
    path
}

fn train(dir: &std::path::Path, input: &std::path::Path, out: &str, extra: &[&str]) -> Vec<u8> {
    let out = dir.join(out);
    let o = bin()
        .arg("train")
        .arg(input)
        .arg("-o")
        .arg(&out)
        .args(["-s", "2", "--every", "2", "--angles", "8", "-q"])
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", common::stderr(&o));
    std::fs::read(out).unwrap()
}

#[test]
fn a_set_trained_on_the_sample_beats_its_cheap_upscale_on_a_held_out_frame() {
    let dir = temp_dir("learned-train");
    let input = frames_file(&dir, 20);
    let bytes = train(&dir, &input, "a.lf", &[]);
    // Deterministic: the same file with one thread.
    assert_eq!(train(&dir, &input, "b.lf", &["-t", "1"]), bytes);
    // Mirrored and transposed views add samples: another set.
    let augmented = train(&dir, &input, "c.lf", &["--augment"]);
    assert_ne!(augmented, bytes);
    assert!(format::decode(&augmented).is_ok());
    // The file round-trips through the format.
    let set = format::decode(&bytes).unwrap();
    assert_eq!(format::encode(&set), bytes);
    assert_eq!(
        (set.scale, set.blur, set.base),
        (2, Blur::Bicubic, Method::Bicubic)
    );
    // Held out: frame 29, never trained on.
    let truth = sample_frame(29, 29, |_, x| x);
    let lr = degrade(&truth, 2, Blur::Bicubic);
    let learned = Learned::new(Arc::new(set)).upscale(&lr);
    let cheap = upscale_frame(&lr, 2, Method::Bicubic, Grid::Centred);
    let lanczos = upscale_frame(&lr, 2, Method::Lanczos3, Grid::Centred);
    let (p_learned, _) = score(std::slice::from_ref(&truth), &[learned]).unwrap();
    let (p_cheap, _) = score(std::slice::from_ref(&truth), &[cheap]).unwrap();
    let (p_lanczos, _) = score(std::slice::from_ref(&truth), &[lanczos]).unwrap();
    eprintln!("held out: learned {p_learned:.3}, Lanczos {p_lanczos:.3}, bicubic {p_cheap:.3}");
    assert!(
        p_learned > p_lanczos + 0.3 && p_lanczos > p_cheap,
        "learned {p_learned:.3}, Lanczos {p_lanczos:.3}, bicubic {p_cheap:.3}"
    );
}

#[test]
fn a_refinement_trained_on_fast_output_improves_fast_on_held_out_frames() {
    let dir = temp_dir("learned-refine");
    let input = frames_file(&dir, 20);
    let bytes = train(&dir, &input, "r.lf", &["--refine", "fast"]);
    // Deterministic: the same file with one thread.
    assert_eq!(
        train(&dir, &input, "r1.lf", &["--refine", "fast", "-t", "1"]),
        bytes
    );
    let set = Arc::new(format::decode(&bytes).unwrap());
    assert_eq!(set.stage, Stage::Refine(Some(Preset::Fast)));
    assert_eq!(format::encode(&set), bytes);
    // Held out: frames 20 to 29, never trained on, in order.
    let truth: Vec<_> = (20..30)
        .map(|k| sample_frame(k, k as u64, |_, x| x))
        .collect();
    let lr: Vec<_> = truth.iter().map(|t| degrade(t, 2, Blur::Bicubic)).collect();
    let fast = Config::new(2).with_preset(Preset::Fast);
    let plain = upscale_all(&fast, &lr).unwrap();
    let refined = fast
        .clone()
        .with_refine(true)
        .with_filters(Some(set.clone()));
    let refined = upscale_all(&refined, &lr).unwrap();
    let (p_plain, _) = score(&truth, &plain).unwrap();
    let (p_refined, _) = score(&truth, &refined).unwrap();
    eprintln!("held out: fast {p_plain:.3}, fast refined {p_refined:.3}");
    assert!(
        p_refined > p_plain + 0.5,
        "fast {p_plain:.3}, refined {p_refined:.3}"
    );
    // Only the luma is refined.
    for (a, b) in refined.iter().zip(&plain) {
        assert_eq!(a.planes[1..], b.planes[1..]);
    }
    // Through the CLI; a refinement is not a single-frame set, and
    // --refine does not follow --interp.
    let out = dir.join("out.y4m");
    let set_path = dir.join("r.lf");
    let run = |extra: &[&str]| {
        bin()
            .arg(&input)
            .arg(&out)
            .args(["-q", "--frames", "3", "--preset", "fast"])
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[
        "--refine",
        "learned",
        "--filters",
        set_path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let (_, n) = common::check_y4m(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(n, 3);
    assert_clean_failure(
        &run(&[
            "--interp",
            "learned",
            "--filters",
            set_path.to_str().unwrap(),
        ]),
        "refine",
    );
    assert_clean_failure(
        &run(&["--interp", "lanczos", "--refine", "learned"]),
        "--interp",
    );
    let interp_set = dir.join("i.lf");
    train(&dir, &input, "i.lf", &[]);
    assert_clean_failure(
        &run(&[
            "--refine",
            "learned",
            "--filters",
            interp_set.to_str().unwrap(),
        ]),
        "interp",
    );
    // --pan is for a refinement.
    let o = bin()
        .arg("train")
        .arg(&input)
        .args(["-o", "x.lf", "--pan", "8"])
        .output()
        .unwrap();
    assert_clean_failure(&o, "--refine");
    // --augment is for pictures.
    let o = bin()
        .arg("train")
        .arg(&input)
        .args(["-o", "x.lf", "--refine", "fast", "--augment"])
        .output()
        .unwrap();
    assert_clean_failure(&o, "--augment");
}

#[test]
fn a_refinement_trains_on_pans_across_still_pictures() {
    let dir = temp_dir("learned-pan");
    // Two sample frames as grey still pictures.
    let stills = dir.join("stills");
    std::fs::create_dir_all(&stills).unwrap();
    for k in [0, 15] {
        let f = sample_frame(k, k as u64, |_, x| x);
        let y = f.luma();
        let img = image::GrayImage::from_fn(176, 144, |x, yy| {
            image::Luma([y.get(x as usize, yy as usize) as u8])
        });
        img.save(stills.join(format!("f{k}.png"))).unwrap();
    }
    let refine = ["--refine", "fast"];
    let single = train(&dir, &stills, "single.lf", &refine);
    let pan = train(
        &dir,
        &stills,
        "pan.lf",
        &[&refine[..], &["--pan", "8"]].concat(),
    );
    assert_ne!(single, pan, "a pan is not the single frame");
    // Deterministic, and the same wherever the pictures are.
    let again = dir.join("again");
    std::fs::create_dir_all(&again).unwrap();
    for k in [0, 15] {
        let name = format!("f{k}.png");
        std::fs::copy(stills.join(&name), again.join(&name)).unwrap();
    }
    let extra = [&refine[..], &["--pan", "8", "-t", "1"]].concat();
    assert_eq!(train(&dir, &again, "pan1.lf", &extra), pan);
    let set = format::decode(&pan).unwrap();
    assert_eq!(set.stage, Stage::Refine(Some(Preset::Fast)));
    // A video is not panned: the same set with and without --pan.
    let input = frames_file(&dir, 6);
    assert_eq!(
        train(&dir, &input, "v.lf", &refine),
        train(
            &dir,
            &input,
            "vp.lf",
            &[&refine[..], &["--pan", "8"]].concat()
        )
    );
}

#[test]
fn the_cli_upscales_with_a_trained_set_and_refuses_bad_ones() {
    let dir = temp_dir("learned-cli");
    let input = frames_file(&dir, 6);
    let bytes = train(&dir, &input, "x2.lf", &[]);
    let set = dir.join("x2.lf");
    let out = dir.join("out.y4m");
    let run = |extra: &[&str]| {
        bin()
            .arg(&input)
            .arg(&out)
            .args(["-q", "--interp", "learned"])
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&["--filters", set.to_str().unwrap()]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let (info, n) = common::check_y4m(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!((info.width, info.height, n), (352, 288, 6));
    // The wrong scale or model for the set.
    assert_clean_failure(&run(&["--filters", set.to_str().unwrap(), "-s", "3"]), "x2");
    assert_clean_failure(
        &run(&["--filters", set.to_str().unwrap(), "--blur", "none"]),
        "--blur none",
    );
    // A damaged file, a file that is not one, a missing one.
    let mut damaged = bytes.clone();
    damaged[200] ^= 0x40;
    let bad = dir.join("damaged.lf");
    std::fs::write(&bad, &damaged).unwrap();
    assert_clean_failure(&run(&["--filters", bad.to_str().unwrap()]), "checksum");
    assert_clean_failure(&run(&["--filters", input.to_str().unwrap()]), "FLOWSRLF");
    assert_clean_failure(&run(&["--filters", "/nonexistent/x.lf"]), "x.lf");
    // --filters without --interp learned.
    let o = bin()
        .arg(&input)
        .arg(&out)
        .args(["-q", "--filters", set.to_str().unwrap()])
        .output()
        .unwrap();
    assert_clean_failure(&o, "--interp learned");
}

#[test]
fn train_refuses_bad_inputs_and_never_overwrites_one() {
    let dir = temp_dir("learned-train-bad");
    let input = frames_file(&dir, 2);
    let before = std::fs::read(&input).unwrap();
    let train = |args: &[&str]| bin().arg("train").args(args).output().unwrap();
    let i = input.to_str().unwrap();
    assert_clean_failure(&train(&[i, "-o", i]), "refusing to overwrite");
    assert_eq!(std::fs::read(&input).unwrap(), before);
    assert_clean_failure(&train(&["/nonexistent/dir", "-o", "x.lf"]), "no such file");
    assert_clean_failure(&train(&[i, "-o", "x.lf", "--patch", "6"]), "--patch 6");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert_clean_failure(
        &train(&[empty.to_str().unwrap(), "-o", "x.lf"]),
        "no pictures",
    );
}

#[test]
fn the_built_in_sets_load_and_say_what_they_are_for() {
    let listed = shipped::available();
    for (scale, blur, stage) in shipped::list() {
        let set = shipped::builtin(scale, blur, stage).unwrap();
        assert_eq!(
            (set.scale, set.blur, set.stage),
            (scale, blur, stage),
            "{listed}"
        );
        let config = match stage {
            Stage::Refine(Some(p)) => Config::new(scale).with_preset(p).with_refine(true),
            Stage::Refine(None) => Config::new(scale).with_refine(true),
            _ => Config::new(scale).with_interp(Some(Method::Learned)),
        };
        assert!(config.with_blur(blur).engine().is_ok());
    }
    // Balanced and quality under --blur none take the set trained on
    // fast; the real-time tier takes no other preset's set.
    let dec = shipped::builtin(2, Blur::None, Stage::Refine(Some(Preset::Quality))).unwrap();
    assert_eq!(dec.stage, Stage::Refine(Some(Preset::Fast)));
    let bi = shipped::builtin(2, Blur::Bicubic, Stage::Refine(Some(Preset::Quality))).unwrap();
    assert_eq!(bi.stage, Stage::Refine(Some(Preset::Quality)));
    // At x4 fast and balanced take quality's (the only x4 refinement).
    for p in [Preset::Fast, Preset::Balanced] {
        let x4 = shipped::builtin(4, Blur::Bicubic, Stage::Refine(Some(p))).unwrap();
        assert_eq!(x4.stage, Stage::Refine(Some(Preset::Quality)));
    }
    assert!(!shipped::has(
        2,
        Blur::Bicubic,
        Stage::Refine(Some(Preset::Realtime))
    ));
    assert!(!shipped::has(
        3,
        Blur::Bicubic,
        Stage::Refine(Some(Preset::Fast))
    ));
    // A scale with no set: a clear error naming the ones there are.
    let err = Config::new(7)
        .with_interp(Some(Method::Learned))
        .engine()
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("x7") && err.contains("flowsr train"), "{err}");
}

#[test]
fn the_built_in_x2_set_beats_lanczos_on_the_sample() {
    // Sample frames 0, 10, 20 (carphone; no shipped set was trained on it).
    let (mut learned, mut lanczos) = (0.0, 0.0);
    for k in [0, 10, 20] {
        let truth = sample_frame(k, k as u64, |_, x| x);
        let lr = degrade(&truth, 2, Blur::Bicubic);
        let set = shipped::builtin(2, Blur::Bicubic, Stage::Interp).unwrap();
        let up = Learned::new(set).upscale(&lr);
        learned += score(std::slice::from_ref(&truth), &[up]).unwrap().0 / 3.0;
        let l = upscale_frame(&lr, 2, Method::Lanczos3, Grid::Centred);
        lanczos += score(std::slice::from_ref(&truth), &[l]).unwrap().0 / 3.0;
    }
    eprintln!("built-in x2: learned {learned:.3}, Lanczos {lanczos:.3}");
    assert!(
        learned > lanczos + 0.5,
        "learned {learned:.3}, Lanczos {lanczos:.3}"
    );
}

#[test]
fn the_built_in_refinement_improves_fast_on_the_sample() {
    // Sample frames 0 to 9 in order (carphone; the built-in refinements
    // were trained on pans across photographs, none on it).
    let truth: Vec<_> = (0..10)
        .map(|k| sample_frame(k, k as u64, |_, x| x))
        .collect();
    let lr: Vec<_> = truth.iter().map(|t| degrade(t, 2, Blur::Bicubic)).collect();
    let fast = Config::new(2).with_preset(Preset::Fast);
    let plain = upscale_all(&fast, &lr).unwrap();
    let refined = upscale_all(&fast.clone().with_refine(true), &lr).unwrap();
    let (p_plain, _) = score(&truth, &plain).unwrap();
    let (p_refined, _) = score(&truth, &refined).unwrap();
    eprintln!("built-in refinement: fast {p_plain:.3}, refined {p_refined:.3}");
    assert!(
        p_refined > p_plain + 0.3,
        "fast {p_plain:.3}, refined {p_refined:.3}"
    );
}

#[test]
fn above_x2_the_presets_start_from_the_learned_upscale() {
    // Sample frames 0 to 5 at x4: with no solve and no fusion the output's
    // luma is the start itself, which is `--interp learned`'s luma.
    let truth: Vec<_> = (0..6)
        .map(|k| sample_frame(k, k as u64, |_, x| x))
        .collect();
    let lr: Vec<_> = truth.iter().map(|t| degrade(t, 4, Blur::Bicubic)).collect();
    let bare = Tuning {
        outer: Some(0),
        fusion: Some(None),
        ..Tuning::default()
    };
    let fast = Config::new(4).with_preset(Preset::Fast);
    let started = upscale_all(&fast.clone().with_tuning(bare), &lr).unwrap();
    let set = shipped::builtin(4, Blur::Bicubic, Stage::Interp).unwrap();
    let learned = Learned::new(set);
    for (out, lr) in started.iter().zip(&lr) {
        assert_eq!(out.luma(), learned.upscale(lr).luma());
    }
    let interp = Tuning {
        upscaler: Some(Upscaler::Interp),
        ..bare
    };
    let lanczos = upscale_all(&fast.clone().with_tuning(interp), &lr).unwrap();
    assert_ne!(lanczos[0].luma(), started[0].luma());
    // The whole preset gains from it.
    let interp = Tuning {
        upscaler: Some(Upscaler::Interp),
        ..Tuning::default()
    };
    let (p_learned, _) = score(&truth, &upscale_all(&fast, &lr).unwrap()).unwrap();
    let (p_interp, _) = score(
        &truth,
        &upscale_all(&fast.with_tuning(interp), &lr).unwrap(),
    )
    .unwrap();
    eprintln!("x4 fast: learned start {p_learned:.3}, Lanczos start {p_interp:.3}");
    assert!(
        p_learned > p_interp + 0.1,
        "learned start {p_learned:.3}, Lanczos start {p_interp:.3}"
    );
    // Asked for where there is no built-in set: a clear error.
    let err = Config::new(2)
        .with_blur(Blur::Gaussian(0.8))
        .with_tuning(Tuning {
            upscaler: Some(Upscaler::Learned),
            ..Tuning::default()
        })
        .engine()
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("upscaler") && err.contains("built in"),
        "{err}"
    );
}

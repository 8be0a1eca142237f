//! The filter file: a small versioned binary format, little-endian.
//!
//! | bytes | field |
//! | --- | --- |
//! | 8 | magic `FLOWSRLF` |
//! | 2 | version (1) |
//! | 1 | scale |
//! | 1 | model: 0 bicubic, 1 Gaussian, 2 box, 3 none (decimation) |
//! | 4 | the Gaussian's sigma (f32; 0 for the others) |
//! | 1 | stage: 0 a single frame's cheap upscale; 1 a multi-frame preset's output, trained on several presets; 2, 3, 4, 5 trained on realtime, fast, balanced, quality |
//! | 1 | cheap upscale: 0 bilinear, 1 bicubic, 2 Lanczos-3, 3 nearest |
//! | 1 | patch side (odd) |
//! | 1 | angle bins |
//! | 1 | strength thresholds `ns` |
//! | 1 | coherence thresholds `nc` |
//! | 4 | tensor window sigma (f32) |
//! | 4 (ns + nc) | the thresholds (f32), strength then coherence |
//! | 4 | filter count `n` (u32: keys x scale^2) |
//! | 4 n patch^2 | the taps (f32), filter by filter, row-major |
//! | 4 | CRC-32 (IEEE) of every byte before it |
//!
//! The reader checks all of it (magic, version, checksum, each field's
//! range, the sizes against each other) and names what is wrong.

use super::{Filters, Layout, Stage};
use crate::error::{Error, Result};
use crate::interp::Method;
use crate::observe::Blur;
use crate::presets::Preset;

const MAGIC: &[u8; 8] = b"FLOWSRLF";
const VERSION: u16 = 1;
/// The presets a refinement may be trained on, in the order of their
/// stage codes (fixed: a code's meaning never changes).
const PRESETS: [Preset; 4] = [
    Preset::Realtime,
    Preset::Fast,
    Preset::Balanced,
    Preset::Quality,
];

/// The file's bytes of `f`.
pub fn encode(f: &Filters) -> Vec<u8> {
    let mut b = Vec::with_capacity(64 + 4 * f.weights().len());
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.push(f.scale as u8);
    let (model, sigma) = match f.blur {
        Blur::Bicubic => (0u8, 0f32),
        Blur::Gaussian(s) => (1, s as f32),
        Blur::Box => (2, 0.0),
        Blur::None => (3, 0.0),
    };
    b.push(model);
    b.extend_from_slice(&sigma.to_le_bytes());
    b.push(match f.stage {
        Stage::Interp => 0,
        Stage::Refine(None) => 1,
        Stage::Refine(Some(p)) => 2 + PRESETS.iter().position(|&q| q == p).unwrap_or(0) as u8,
    });
    b.push(match f.base {
        Method::Bilinear => 0,
        Method::Bicubic => 1,
        Method::Nearest => 3,
        _ => 2,
    });
    b.push(f.patch as u8);
    let l = &f.layout;
    b.push(l.angles as u8);
    b.push(l.strength.len() as u8);
    b.push(l.coherence.len() as u8);
    b.extend_from_slice(&l.sigma.to_le_bytes());
    for t in l.strength.iter().chain(&l.coherence) {
        b.extend_from_slice(&t.to_le_bytes());
    }
    b.extend_from_slice(&(f.len() as u32).to_le_bytes());
    for w in f.weights() {
        b.extend_from_slice(&w.to_le_bytes());
    }
    let crc = crc32fast::hash(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

/// A reader over the file's bytes that names the field it fails on.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

fn bad(what: &str) -> Error {
    Error::InvalidArgument(format!("not a usable flowsr filter file: {what}"))
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        let Some(end) = end else {
            return Err(bad(&format!("it ends inside the {field}")));
        };
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u8(&mut self, field: &str) -> Result<u8> {
        Ok(self.take(1, field)?[0])
    }

    fn f32(&mut self, field: &str) -> Result<f32> {
        let s = self.take(4, field)?;
        Ok(f32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }

    fn u32(&mut self, field: &str) -> Result<u32> {
        let s = self.take(4, field)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
}

/// The filter set in `bytes` (see the module docs for what is checked).
pub fn decode(bytes: &[u8]) -> Result<Filters> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(bad("it does not start with FLOWSRLF"));
    }
    if bytes.len() < MAGIC.len() + 6 {
        return Err(bad("it is too short"));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    let mut r = Reader { b: body, at: 8 };
    let version = u16::from_le_bytes([r.u8("version")?, r.u8("version")?]);
    if version != VERSION {
        return Err(bad(&format!(
            "version {version} (this flowsr reads version {VERSION})"
        )));
    }
    if crc32fast::hash(body) != stored {
        return Err(bad("its checksum does not match (the file is damaged)"));
    }
    let scale = r.u8("scale")? as usize;
    let model = r.u8("model")?;
    let sigma = r.f32("model's sigma")?;
    let blur = match model {
        0 => Blur::Bicubic,
        1 if sigma.is_finite() && sigma > 0.0 && sigma <= 16.0 => Blur::Gaussian(sigma as f64),
        1 => return Err(bad(&format!("Gaussian sigma {sigma}"))),
        2 => Blur::Box,
        3 => Blur::None,
        m => return Err(bad(&format!("unknown model {m}"))),
    };
    let stage = match r.u8("stage")? {
        0 => Stage::Interp,
        1 => Stage::Refine(None),
        s => match PRESETS.get((s as usize).wrapping_sub(2)) {
            Some(&p) => Stage::Refine(Some(p)),
            None => return Err(bad(&format!("unknown stage {s}"))),
        },
    };
    let base = match r.u8("cheap upscale")? {
        0 => Method::Bilinear,
        1 => Method::Bicubic,
        2 => Method::Lanczos3,
        3 => Method::Nearest,
        m => return Err(bad(&format!("unknown cheap upscale {m}"))),
    };
    let patch = r.u8("patch side")? as usize;
    let angles = r.u8("angle bins")? as usize;
    let ns = r.u8("strength bins")? as usize;
    let nc = r.u8("coherence bins")? as usize;
    let tensor_sigma = r.f32("tensor sigma")?;
    let mut thresholds = Vec::with_capacity(ns + nc);
    for _ in 0..ns + nc {
        thresholds.push(r.f32("thresholds")?);
    }
    let coherence = thresholds.split_off(ns);
    let layout = Layout {
        angles,
        strength: thresholds,
        coherence,
        sigma: tensor_sigma,
    };
    let n = r.u32("filter count")? as usize;
    let scale_ok = crate::interp::SCALES.contains(&scale);
    if !scale_ok {
        return Err(bad(&format!("scale {scale}")));
    }
    if n != layout.keys() * scale * scale {
        return Err(bad(&format!(
            "{n} filters where its layout has {}",
            layout.keys() * scale * scale
        )));
    }
    let taps = n
        .checked_mul(patch * patch)
        .ok_or_else(|| bad("its size overflows"))?;
    let raw = r.take(
        taps.checked_mul(4)
            .ok_or_else(|| bad("its size overflows"))?,
        "taps",
    )?;
    if r.at != body.len() {
        return Err(bad(&format!("{} bytes after the taps", body.len() - r.at)));
    }
    let weights = raw
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Filters::new(scale, blur, stage, base, layout, patch, weights).map_err(|e| bad(&e.to_string()))
}

/// Reads the filter file at `path`.
pub fn read(path: &std::path::Path) -> Result<Filters> {
    let bytes = std::fs::read(path)
        .map_err(|e| Error::io(format!("cannot read filter file {}", path.display()), e))?;
    decode(&bytes).map_err(|e| Error::InvalidArgument(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set() -> Filters {
        let layout = Layout {
            angles: 3,
            strength: vec![0.01, 0.04],
            coherence: vec![0.4],
            sigma: 1.25,
        };
        let n = layout.keys() * 9 * 25;
        let weights = (0..n).map(|i| (i as f32).sin()).collect();
        Filters::new(
            3,
            Blur::Gaussian(1.2),
            Stage::Interp,
            Method::Lanczos3,
            layout,
            5,
            weights,
        )
        .unwrap()
    }

    #[test]
    fn a_set_round_trips() {
        let f = set();
        let bytes = encode(&f);
        let back = decode(&bytes).unwrap();
        // The Gaussian's sigma goes through f32.
        assert_eq!(back.blur, Blur::Gaussian(1.2f32 as f64));
        assert_eq!(back.weights(), f.weights());
        assert_eq!(back.layout, f.layout);
        assert_eq!(
            (back.scale, back.patch, back.base),
            (3, 5, Method::Lanczos3)
        );
        assert_eq!(encode(&back), bytes);
    }

    #[test]
    fn every_stage_and_base_round_trips_and_an_unknown_stage_is_refused() {
        let stages = PRESETS.map(|p| Stage::Refine(Some(p)));
        for stage in [Stage::Interp, Stage::Refine(None)]
            .into_iter()
            .chain(stages)
        {
            let f = Filters { stage, ..set() };
            assert_eq!(decode(&encode(&f)).unwrap().stage, stage);
        }
        for base in [
            Method::Nearest,
            Method::Bilinear,
            Method::Bicubic,
            Method::Lanczos3,
        ] {
            let f = Filters { base, ..set() };
            assert_eq!(decode(&encode(&f)).unwrap().base, base);
        }
        // Stage byte 6, with a valid checksum.
        let mut bytes = encode(&set());
        bytes.truncate(bytes.len() - 4);
        bytes[16] = 6;
        let crc = crc32fast::hash(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        let err = decode(&bytes).unwrap_err().to_string();
        assert!(err.contains("unknown stage 6"), "{err}");
    }

    #[test]
    fn damaged_files_are_refused_with_a_reason() {
        let bytes = encode(&set());
        let msg = |b: &[u8]| decode(b).unwrap_err().to_string();
        assert!(msg(b"PNG....").contains("FLOWSRLF"));
        assert!(msg(&bytes[..bytes.len() - 1]).contains("checksum"));
        let mut flipped = bytes.clone();
        flipped[100] ^= 1;
        assert!(msg(&flipped).contains("checksum"));
        let mut v2 = bytes.clone();
        v2[8] = 2;
        assert!(msg(&v2).contains("version 2"));
        // Any single truncation is refused, never a panic.
        for n in 0..bytes.len() {
            assert!(decode(&bytes[..n]).is_err(), "{n}");
        }
        // A field out of range with a valid checksum.
        let mut scale = bytes[..bytes.len() - 4].to_vec();
        scale[10] = 1;
        let crc = crc32fast::hash(&scale);
        scale.extend_from_slice(&crc.to_le_bytes());
        assert!(msg(&scale).contains("scale 1"), "{}", msg(&scale));
    }
}

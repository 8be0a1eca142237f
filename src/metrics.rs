//! Quality metrics: PSNR and SSIM (placeholder until the metrics branch lands).

use crate::error::{Error, Result};
use crate::io::Source;

pub struct Report;

impl Report {
    pub fn table(&self) -> String {
        String::new()
    }
}

pub fn compare(_r: &mut dyn Source, _t: &mut dyn Source, _crop: usize) -> Result<Report> {
    Err(Error::Unsupported("metrics are not written yet".into()))
}

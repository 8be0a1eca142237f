//! Still images and numbered image sequences (to be written).

use super::{Sink, Source, StreamInfo};
use crate::error::{Error, Result};
use crate::frame::{Frame, Limits};

/// Frames read from one still image or a numbered sequence.
pub struct ImageSource {
    info: StreamInfo,
}

impl ImageSource {
    pub fn open(path: &str, _limits: Limits) -> Result<Self> {
        Err(Error::Unsupported(format!(
            "{path}: image input is not written yet"
        )))
    }
}

impl Source for ImageSource {
    fn info(&self) -> &StreamInfo {
        &self.info
    }
    fn read_frame(&mut self) -> Result<Option<Frame>> {
        Ok(None)
    }
}

/// Frames written as PNG files.
pub struct ImageSink;

impl ImageSink {
    pub fn create(path: &str, _info: &StreamInfo) -> Result<Self> {
        Err(Error::Unsupported(format!(
            "{path}: image output is not written yet"
        )))
    }
}

impl Sink for ImageSink {
    fn write_frame(&mut self, _frame: &Frame) -> Result<()> {
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

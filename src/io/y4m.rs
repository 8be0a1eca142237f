//! YUV4MPEG2 reading and writing (to be written).

use super::{Sink, Source, StreamInfo};
use crate::error::{Error, Result};
use crate::frame::{Frame, Limits};

pub struct Y4mReader {
    info: StreamInfo,
}

impl Y4mReader {
    pub fn open(path: &str, _limits: Limits) -> Result<Self> {
        Err(Error::Unsupported(format!("{path}: not written yet")))
    }
}

impl Source for Y4mReader {
    fn info(&self) -> &StreamInfo {
        &self.info
    }
    fn read_frame(&mut self) -> Result<Option<Frame>> {
        Ok(None)
    }
}

pub struct Y4mWriter;

impl Y4mWriter {
    pub fn create(path: &str, _info: &StreamInfo) -> Result<Self> {
        Err(Error::Unsupported(format!("{path}: not written yet")))
    }
}

impl Sink for Y4mWriter {
    fn write_frame(&mut self, _frame: &Frame) -> Result<()> {
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

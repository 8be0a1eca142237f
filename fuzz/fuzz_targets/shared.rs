//! What both fuzz targets need: a writer into memory that the target can
//! still read once the `Y4mWriter` owning it is gone.

use std::io::Write;
use std::sync::{Arc, Mutex};

/// Appends everything written to a shared buffer.
pub struct Shared(pub Arc<Mutex<Vec<u8>>>);

impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

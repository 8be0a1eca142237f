//! `flowsr metrics`: PSNR and SSIM of one clip against another.

use flowsr::{Limits, Result, io, metrics};

use crate::args::MetricsArgs;

pub fn run(args: &MetricsArgs) -> Result<()> {
    let limits = Limits::default();
    let mut reference = io::open_source(&args.reference, limits)?;
    let mut test = io::open_source(&args.test, limits)?;
    let report = metrics::compare(reference.as_mut(), test.as_mut(), args.crop)?;
    println!("{report}");
    Ok(())
}

//! Quality metrics: PSNR and SSIM (to be written).

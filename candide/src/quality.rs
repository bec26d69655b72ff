//! Quality helpers: Y-PSNR over a frame and over a mask.

/// PSNR values are capped here: identical planes would otherwise be +∞.
pub const PSNR_CAP_DB: f64 = 99.0;

/// PSNR of a sum of squared errors over `count` samples (dB, capped at 99; 99 for none).
pub fn psnr_from_sse(sse: f64, count: usize) -> f64 {
    if count == 0 {
        return PSNR_CAP_DB;
    }
    let mse = sse / count as f64;
    if mse <= 0.0 {
        return PSNR_CAP_DB;
    }
    (10.0 * (255.0 * 255.0 / mse).log10()).min(PSNR_CAP_DB)
}

/// PSNR between two planes of equal size (dB, capped at 99).
pub fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let n = a.len().min(b.len());
    let sse: f64 = a[..n]
        .iter()
        .zip(&b[..n])
        .map(|(&x, &y)| {
            let d = x as f64 - y as f64;
            d * d
        })
        .sum();
    psnr_from_sse(sse, n)
}

/// Sum of squared differences over the pixels where `mask` is non-zero, and their count.
pub fn masked_sse(a: &[u8], b: &[u8], mask: &[u8]) -> (f64, usize) {
    let mut sse = 0.0;
    let mut count = 0usize;
    for ((&x, &y), &m) in a.iter().zip(b).zip(mask) {
        if m != 0 {
            let d = x as f64 - y as f64;
            sse += d * d;
            count += 1;
        }
    }
    (sse, count)
}

/// PSNR over the pixels where `mask` is non-zero (dB, capped at 99; 99 for an empty mask).
pub fn psnr_masked(a: &[u8], b: &[u8], mask: &[u8]) -> f64 {
    let (sse, count) = masked_sse(a, b, mask);
    psnr_from_sse(sse, count)
}

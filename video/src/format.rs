//! The frame format of a video, and the parsers of the sizes and rates users type.

use crate::error::VideoError;
use candide::{ChromaSiting, Frame};
use std::path::Path;

/// The format of a video: what a y4m header or a stream header says about its frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoFormat {
    pub width: usize,
    pub height: usize,
    /// Frame rate as (numerator, denominator).
    pub fps: (u32, u32),
    /// Pixel aspect (pixel width / height) as (numerator, denominator).
    pub pixel_aspect: (u32, u32),
    pub siting: ChromaSiting,
}

impl VideoFormat {
    /// Square pixels, centred chroma.
    pub fn new(width: usize, height: usize, fps: (u32, u32)) -> VideoFormat {
        VideoFormat {
            width,
            height,
            fps,
            pixel_aspect: (1, 1),
            siting: ChromaSiting::Center,
        }
    }

    /// Frames per second (30 when the rate is degenerate).
    pub fn fps_f64(&self) -> f64 {
        if self.fps.0 == 0 || self.fps.1 == 0 {
            30.0
        } else {
            self.fps.0 as f64 / self.fps.1 as f64
        }
    }

    /// Pixel width / pixel height; 1 for square pixels and for nonsense (0, or outside
    /// 0.01..100), so that a bad file header cannot poison every coordinate.
    pub fn pixel_aspect_f64(&self) -> f64 {
        let (n, d) = self.pixel_aspect;
        if n == 0 || d == 0 {
            return 1.0;
        }
        let par = n as f64 / d as f64;
        if par.is_finite() && par > 0.01 && par < 100.0 {
            par
        } else {
            1.0
        }
    }

    /// Bytes of one raw 4:2:0 frame.
    pub fn frame_bytes(&self) -> usize {
        Frame::byte_len(self.width, self.height)
    }

    /// Whether `frame` has this format's size.
    pub fn fits(&self, frame: &Frame) -> bool {
        frame.width() == self.width && frame.height() == self.height
    }

    /// An error for a frame of another size.
    pub(crate) fn check(&self, index: u64, frame: &Frame) -> Result<(), VideoError> {
        if self.fits(frame) {
            Ok(())
        } else {
            Err(VideoError::FrameSize {
                index,
                got_width: frame.width(),
                got_height: frame.height(),
                width: self.width,
                height: self.height,
            })
        }
    }
}

/// Parses `WxH`, `qcif`, `cif`, `sqcif`, `4cif`, `16cif` (case-insensitive).
pub fn parse_size(text: &str) -> Result<(usize, usize), VideoError> {
    size_token(text).ok_or_else(|| VideoError::BadSize(text.to_string()))
}

fn size_token(token: &str) -> Option<(usize, usize)> {
    let t = token.to_ascii_lowercase();
    let named = match t.as_str() {
        "sqcif" => Some((128, 96)),
        "qcif" => Some((176, 144)),
        "cif" => Some((352, 288)),
        "4cif" => Some((704, 576)),
        "16cif" => Some((1408, 1152)),
        _ => None,
    };
    if named.is_some() {
        return named;
    }
    let (w, h) = t.split_once('x')?;
    if w.is_empty() || h.is_empty() || !w.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    if !h.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let (w, h): (usize, usize) = (w.parse().ok()?, h.parse().ok()?);
    ((2..=16_384).contains(&w) && (2..=16_384).contains(&h)).then_some((w, h))
}

/// The frame size named by a whole token of a file name (tokens are delimited by
/// anything not alphanumeric): `carphone_qcif.yuv` → 176x144, `foo-352x288.yuv` →
/// 352x288; `qcif` is not read as `cif`. The first token that names a size wins.
pub fn size_from_name(name: &str) -> Option<(usize, usize)> {
    let file = Path::new(name)
        .file_name()
        .and_then(|f| f.to_str())
        .unwrap_or(name);
    file.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|t| !t.is_empty())
        .find_map(size_token)
}

/// Parses a frame rate: `30`, `29.97`, `30000/1001`, `25:1`.
pub fn parse_rate(text: &str) -> Result<(u32, u32), VideoError> {
    let bad = || VideoError::BadRate(text.to_string());
    if let Some((n, d)) = text.split_once(['/', ':']) {
        let n: u32 = n.trim().parse().map_err(|_| bad())?;
        let d: u32 = d.trim().parse().map_err(|_| bad())?;
        return if n > 0 && d > 0 {
            Ok((n, d))
        } else {
            Err(bad())
        };
    }
    let v: f64 = text.trim().parse().map_err(|_| bad())?;
    if !(v.is_finite() && v > 0.0 && v <= 1000.0) {
        return Err(bad());
    }
    if (v - v.round()).abs() < 1e-9 {
        return Ok((v.round() as u32, 1));
    }
    // 29.97 → 30000/1001 and friends, else a millesimal fraction.
    for base in [24.0f64, 30.0, 60.0, 120.0] {
        if (v - base * 1000.0 / 1001.0).abs() < 0.006 {
            return Ok(((base * 1000.0) as u32, 1001));
        }
    }
    Ok(((v * 1000.0).round() as u32, 1000))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_come_from_whole_name_tokens() {
        assert_eq!(size_from_name("carphone_qcif.yuv"), Some((176, 144)));
        assert_eq!(size_from_name("/a/b/akiyo_cif.yuv"), Some((352, 288)));
        assert_eq!(size_from_name("clip-640x480-30.yuv"), Some((640, 480)));
        assert_eq!(size_from_name("QCIF.yuv"), Some((176, 144)));
        // "qcif" is not "cif"; "xcif" and "mycif" are no sizes at all.
        assert_eq!(size_from_name("mycif.yuv"), None);
        assert_eq!(size_from_name("clip.yuv"), None);
        assert_eq!(size_from_name("0x0.yuv"), None);
        // Directories do not count.
        assert_eq!(size_from_name("/data/qcif/clip.yuv"), None);
    }

    #[test]
    fn rates_parse_as_fractions() {
        assert_eq!(parse_rate("30").ok(), Some((30, 1)));
        assert_eq!(parse_rate("29.97").ok(), Some((30000, 1001)));
        assert_eq!(parse_rate("30000/1001").ok(), Some((30000, 1001)));
        assert_eq!(parse_rate("12.5").ok(), Some((12500, 1000)));
        assert!(parse_rate("0").is_err());
        assert!(parse_rate("fast").is_err());
        assert!(parse_rate("1/0").is_err());
    }

    #[test]
    fn nonsense_pixel_aspects_count_as_square() {
        let mut f = VideoFormat::new(176, 144, (30, 1));
        f.pixel_aspect = (128, 117);
        assert_eq!(f.pixel_aspect_f64(), 128.0 / 117.0);
        for par in [(0, 1), (1, 0), (1, 1000), (1000, 1)] {
            f.pixel_aspect = par;
            assert_eq!(f.pixel_aspect_f64(), 1.0, "{par:?}");
        }
    }
}

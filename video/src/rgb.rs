//! BT.601 limited-range YUV ↔ RGB, the one conversion of the project: the face networks'
//! input, PNG output, overlays and contact sheets all use it.

use candide::frame::chroma_size;
use candide::{ChromaSiting, Frame};
use image::{Rgb, RgbImage};

/// Bilinear RGB (0..255, unrounded) at a frame position (pixel centres at integers),
/// chroma interpolated at its true siting.
#[inline]
pub fn rgb_at(frame: &Frame, siting: ChromaSiting, x: f32, y: f32) -> [f32; 3] {
    let (ox, oy) = siting.offset();
    // Chroma sample k sits at luma position 2k + offset.
    let cx = (x - ox) * 0.5;
    let cy = (y - oy) * 0.5;
    let luma = (frame.y.sample(x, y) - 16.0) * (255.0 / 219.0);
    let u = (frame.u.sample(cx, cy) - 128.0) * (255.0 / 224.0);
    let v = (frame.v.sample(cx, cy) - 128.0) * (255.0 / 224.0);
    // BT.601: R = Y + 1.402 V, G = Y − 0.344136 U − 0.714136 V, B = Y + 1.772 U.
    [
        (luma + 1.402 * v).clamp(0.0, 255.0),
        (luma - 0.344_136 * u - 0.714_136 * v).clamp(0.0, 255.0),
        (luma + 1.772 * u).clamp(0.0, 255.0),
    ]
}

/// A whole frame as an RGB image ([`rgb_at`] at every pixel, rounded).
pub fn to_rgb(frame: &Frame, siting: ChromaSiting) -> RgbImage {
    let (w, h) = (frame.width(), frame.height());
    let mut img = RgbImage::new(w as u32, h as u32);
    if w == 0 || h == 0 || frame.u.width == 0 || frame.u.height == 0 {
        return img;
    }
    for (x, y, p) in img.enumerate_pixels_mut() {
        let rgb = rgb_at(frame, siting, x as f32, y as f32);
        *p = Rgb(rgb.map(|c| c.round() as u8));
    }
    img
}

/// RGB to BT.601 limited-range 4:2:0, chroma = the mean of each 2x2 block (centred
/// siting).
pub fn from_rgb(img: &RgbImage) -> Frame {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut frame = Frame::filled(w, h, 16, 128, 128);
    let (cw, ch) = chroma_size(w, h);
    let mut u_sum = vec![0f32; cw * ch];
    let mut v_sum = vec![0f32; cw * ch];
    let mut count = vec![0f32; cw * ch];
    for y in 0..h {
        for x in 0..w {
            let [r, g, b] = img
                .get_pixel(x as u32, y as u32)
                .0
                .map(|c| c as f32 / 255.0);
            frame.y.data[y * w + x] = (16.0 + 65.481 * r + 128.553 * g + 24.966 * b).round() as u8;
            let c = (y / 2) * cw + x / 2;
            u_sum[c] += 128.0 - 37.797 * r - 74.203 * g + 112.0 * b;
            v_sum[c] += 128.0 + 112.0 * r - 93.786 * g - 18.214 * b;
            count[c] += 1.0;
        }
    }
    for c in 0..cw * ch {
        frame.u.data[c] = (u_sum[c] / count[c]).round().clamp(0.0, 255.0) as u8;
        frame.v.data[c] = (v_sum[c] / count[c]).round().clamp(0.0, 255.0) as u8;
    }
    frame
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_colours() {
        // Limited-range black, white and the BT.601 primaries (Y, U, V from the
        // standard's matrix) give their RGB within rounding.
        let cases: [([u8; 3], [u8; 3]); 5] = [
            ([16, 128, 128], [0, 0, 0]),
            ([235, 128, 128], [255, 255, 255]),
            ([81, 90, 240], [255, 0, 0]),
            ([145, 54, 34], [0, 255, 0]),
            ([41, 240, 110], [0, 0, 255]),
        ];
        for ([y, u, v], rgb) in cases {
            let f = Frame::filled(4, 4, y, u, v);
            let got = to_rgb(&f, ChromaSiting::Center).get_pixel(1, 1).0;
            for c in 0..3 {
                assert!(
                    (got[c] as i32 - rgb[c] as i32).abs() <= 2,
                    "{y} {u} {v}: {got:?} vs {rgb:?}"
                );
            }
            let back = from_rgb(&RgbImage::from_pixel(2, 2, Rgb(rgb)));
            assert!((back.y.data[0] as i32 - y as i32).abs() <= 1);
            assert!((back.u.data[0] as i32 - u as i32).abs() <= 1);
            assert!((back.v.data[0] as i32 - v as i32).abs() <= 1);
        }
    }

    #[test]
    fn chroma_is_read_at_its_siting() {
        // A chroma edge between columns 0 and 1 of the chroma plane: with left siting,
        // luma column 2 sits exactly on chroma column 1; with centred siting it is a
        // quarter of the way from column 0.
        let mut f = Frame::filled(8, 4, 128, 128, 128);
        for y in 0..2 {
            f.v.data[y * 4] = 0;
        }
        let left = rgb_at(&f, ChromaSiting::Left, 2.0, 1.0);
        let centre = rgb_at(&f, ChromaSiting::Center, 2.0, 1.0);
        let flat = rgb_at(
            &Frame::filled(8, 4, 128, 128, 128),
            ChromaSiting::Left,
            2.0,
            1.0,
        );
        assert_eq!(left, flat);
        assert!(centre[0] < left[0] - 10.0, "{centre:?} {left:?}");
    }
}

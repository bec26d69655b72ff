//! Pictures for people: frames as RGB, the projected mesh drawn over them, and
//! contact sheets of several frames side by side.

use candide::{Frame, ImagePoint, Model};
use image::{Rgb, RgbImage};

/// BT.601 limited-range YUV to RGB, chroma upsampled by nearest neighbour.
pub fn frame_to_rgb(frame: &Frame) -> RgbImage {
    let (w, h) = (frame.width(), frame.height());
    let mut img = RgbImage::new(w as u32, h as u32);
    for y in 0..h {
        for x in 0..w {
            let yy = (frame.y.get(x, y) as f32 - 16.0) * 1.164;
            let u = frame.u.get(x / 2, y / 2) as f32 - 128.0;
            let v = frame.v.get(x / 2, y / 2) as f32 - 128.0;
            let r = yy + 1.596 * v;
            let g = yy - 0.392 * u - 0.813 * v;
            let b = yy + 2.017 * u;
            img.put_pixel(
                x as u32,
                y as u32,
                Rgb([r, g, b].map(|c| c.round().clamp(0.0, 255.0) as u8)),
            );
        }
    }
    img
}

/// RGB to BT.601 limited-range 4:2:0 (chroma = mean of each 2x2 block).
pub fn rgb_to_frame(img: &RgbImage) -> Frame {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut frame = Frame::filled(w, h, 16, 128, 128);
    let (cw, ch) = candide::frame::chroma_size(w, h);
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

/// Draws a line (Bresenham), clipped to the image.
pub fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), colour: Rgb<u8>) {
    if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
        return;
    }
    let (mut x0, mut y0) = (a.0.round() as i64, a.1.round() as i64);
    let (x1, y1) = (b.0.round() as i64, b.1.round() as i64);
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    for _ in 0..=(dx.max(-dy) + 1).min(100_000) {
        if x0 >= 0 && y0 >= 0 && (x0 as u32) < img.width() && (y0 as u32) < img.height() {
            img.put_pixel(x0 as u32, y0 as u32, colour);
        }
        if x0 == x1 && y0 == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x0 += sx;
        }
        if e2 <= dx {
            err += dx;
            y0 += sy;
        }
    }
}

/// The projected mesh over an image: edges in `colour`, upscaled `zoom` times first
/// so that QCIF overlays stay readable.
pub fn mesh_overlay(frame: &Frame, model: &Model, points: &[ImagePoint], zoom: u32) -> RgbImage {
    let rgb = frame_to_rgb(frame);
    let mut img = image::imageops::resize(
        &rgb,
        rgb.width() * zoom,
        rgb.height() * zoom,
        image::imageops::FilterType::Triangle,
    );
    let z = zoom as f64;
    let at = |i: u16| {
        let p = points[i as usize].position;
        ((p.x + 0.5) * z - 0.5, (p.y + 0.5) * z - 0.5)
    };
    for f in &model.faces {
        for k in 0..3 {
            draw_line(&mut img, at(f[k]), at(f[(k + 1) % 3]), Rgb([0, 255, 80]));
        }
    }
    img
}

/// Images side by side in rows (all images of a row should share a height).
pub fn contact_sheet(rows: &[Vec<RgbImage>]) -> RgbImage {
    let gap = 4u32;
    let width = rows
        .iter()
        .map(|r| r.iter().map(|i| i.width() + gap).sum::<u32>())
        .max()
        .unwrap_or(0);
    let height: u32 = rows
        .iter()
        .map(|r| r.iter().map(|i| i.height()).max().unwrap_or(0) + gap)
        .sum();
    let mut sheet = RgbImage::from_pixel(width.max(1), height.max(1), Rgb([32, 32, 32]));
    let mut y = 0;
    for row in rows {
        let mut x = 0;
        for img in row {
            image::imageops::overlay(&mut sheet, img, x as i64, y as i64);
            x += img.width() + gap;
        }
        y += row.iter().map(|i| i.height()).max().unwrap_or(0) + gap;
    }
    sheet
}

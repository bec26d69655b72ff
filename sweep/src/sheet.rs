//! Contact sheets: the original and each point's decoded frames, a few frames across
//! the clip, one picture per sequence.

use crate::plot::draw_text;
use candide::Frame;
use facecodec_video::draw::{contact_sheet, upscale};
use facecodec_video::rgb::to_rgb;
use facecodec_video::VideoFormat;
use image::{Rgb, RgbImage};

/// Frames a sheet shows of a sequence.
pub const SHEET_FRAMES: usize = 5;

/// One row of a sheet: its label (lines) and its frames (index, frame).
pub struct SheetRow {
    pub label: Vec<String>,
    pub frames: Vec<(u64, Frame)>,
}

const LABEL_WIDTH: u32 = 250;

/// The sheet: row 0 is normally the original; each tile of it carries its frame
/// number. QCIF-sized frames are shown twice their size.
pub fn render(format: &VideoFormat, rows: &[SheetRow]) -> RgbImage {
    let zoom = if format.width < 320 { 2 } else { 1 };
    let tile_h = (format.height as u32 * zoom).max(60);
    let picture_rows: Vec<Vec<RgbImage>> = rows
        .iter()
        .enumerate()
        .map(|(r, row)| {
            let mut label = RgbImage::from_pixel(LABEL_WIDTH, tile_h, Rgb([32, 32, 32]));
            for (i, line) in row.label.iter().enumerate() {
                draw_text(&mut label, line, 8, 8 + 22 * i as i32, 17, [235, 235, 235]);
            }
            let mut tiles = vec![label];
            for (index, frame) in &row.frames {
                let mut tile = upscale(&to_rgb(frame, format.siting), zoom);
                if r == 0 {
                    // On a dark box: the frame behind may be bright.
                    let text = format!("frame {index}");
                    let w = (10 + 9 * text.len() as u32).min(tile.width());
                    for y in 0..22.min(tile.height()) {
                        for x in 0..w {
                            tile.put_pixel(x, y, Rgb([24, 24, 24]));
                        }
                    }
                    draw_text(&mut tile, &text, 5, 3, 16, [255, 255, 0]);
                }
                tiles.push(tile);
            }
            tiles
        })
        .collect();
    contact_sheet(&picture_rows)
}

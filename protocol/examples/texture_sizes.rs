//! Prints the reference-texture size and PSNR per JPEG quality on the first frame of
//! the recorded sequences in `../shared` (FACECODEC_SHARED).
//!
//! `cargo run --release -p facecodec-protocol --example texture_sizes`

use candide::Plane;
use facecodec_protocol::{decode_texture, encode_texture};
use facecodec_video::{FileSource, FrameSource, RawOptions};

fn psnr(a: &Plane, b: &Plane) -> f64 {
    candide::quality::psnr(&a.data, &b.data)
}

fn main() {
    for name in ["carphone_qcif.y4m", "miss_am_qcif.y4m", "akiyo_cif.y4m"] {
        let Some(path) = facecodec_tests::shared_sequence(name) else {
            println!("{name}: not found");
            continue;
        };
        let Ok(mut source) = FileSource::open(&path.to_string_lossy(), RawOptions::default())
        else {
            continue;
        };
        let Ok(Some(first)) = source.next_frame() else {
            continue;
        };
        let f = &first;
        for q in [20u8, 25, 30, 35, 40, 50, 60, 75] {
            let Ok(bytes) = encode_texture(f, q) else {
                continue;
            };
            let Ok(g) = decode_texture(&bytes, f.width(), f.height()) else {
                continue;
            };
            println!(
                "{name} {}x{} quality {q}: {} bytes, PSNR Y {:.2} U {:.2} V {:.2} dB",
                f.width(),
                f.height(),
                bytes.len(),
                psnr(&f.y, &g.y),
                psnr(&f.u, &g.u),
                psnr(&f.v, &g.v)
            );
        }
    }
}

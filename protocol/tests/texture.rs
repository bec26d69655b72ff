//! The reference texture: round trip, size budgets at QCIF and CIF on the recorded
//! sequences, hostile data.

use candide::frame::chroma_size;
use candide::{Frame, Plane};
use facecodec_protocol::*;

fn psnr(a: &Plane, b: &Plane) -> f64 {
    candide::quality::psnr(&a.data, &b.data)
}

/// A smooth synthetic frame (gradients and a disc) of odd size.
fn synthetic(w: usize, h: usize) -> Frame {
    let (cw, ch) = chroma_size(w, h);
    let mut y = Plane::new(w, h, 0);
    for i in 0..h {
        for j in 0..w {
            let d =
                ((i as f64 - h as f64 / 2.0).powi(2) + (j as f64 - w as f64 / 2.0).powi(2)).sqrt();
            y.data[i * w + j] = if d < h as f64 / 3.0 {
                200
            } else {
                (j * 255 / w) as u8
            };
        }
    }
    let u = Plane::from_data(cw, ch, (0..cw * ch).map(|k| (100 + k % 40) as u8).collect()).unwrap();
    let v = Plane::new(cw, ch, 150);
    Frame::from_planes(y, u, v).unwrap()
}

#[test]
fn round_trip_keeps_size_and_quality() {
    let f = synthetic(99, 67);
    let bytes = encode_texture(&f, 75).unwrap();
    let g = decode_texture(&bytes, 99, 67).unwrap();
    assert_eq!((g.width(), g.height()), (99, 67));
    assert_eq!((g.u.width, g.u.height), (50, 34));
    assert!(psnr(&f.y, &g.y) > 30.0, "{}", psnr(&f.y, &g.y));
    assert!(psnr(&f.u, &g.u) > 30.0);
    assert!(psnr(&f.v, &g.v) > 40.0);
    // Higher quality, more bytes.
    assert!(encode_texture(&f, 90).unwrap().len() > encode_texture(&f, 30).unwrap().len());
    // Wrong size is refused.
    assert!(decode_texture(&bytes, 98, 67).is_err());
}

#[test]
fn shared_tables_save_bytes() {
    // The U and V JPEGs carry no tables: the total is well below three full JPEGs.
    let f = Frame::filled(64, 64, 128, 128, 128);
    let bytes = encode_texture(&f, 50).unwrap();
    assert!(
        bytes.len() < 700,
        "{} bytes for a flat 64x64 frame",
        bytes.len()
    );
}

#[test]
fn hostile_texture_data_is_an_error() {
    let f = synthetic(32, 32);
    let bytes = encode_texture(&f, 50).unwrap();
    for cut in (0..bytes.len()).step_by(7) {
        assert!(decode_texture(&bytes[..cut], 32, 32).is_err(), "cut {cut}");
    }
    let mut rng = facecodec_protocol::trajectories::SplitMix::new(3);
    for _ in 0..100 {
        let mut b = bytes.clone();
        let i = (rng.next_u64() as usize) % b.len();
        b[i] ^= 1 << (rng.next_u64() % 8);
        let _ = decode_texture(&b, 32, 32);
    }
    assert!(decode_texture(&[], 32, 32).is_err());
    assert!(decode_texture(&bytes, 0, 32).is_err());
}

fn first_frame(name: &str) -> Option<Frame> {
    use facecodec_video::{FileSource, FrameSource, RawOptions};
    let path = facecodec_tests::shared_sequence(name)?;
    let mut source = FileSource::open(&path.to_string_lossy(), RawOptions::default()).ok()?;
    source.next_frame().ok()?
}

#[test]
#[ignore = "needs ../shared"]
fn default_quality_meets_budgets_on_recorded_sequences() {
    for (name, budget) in [
        ("carphone_qcif.y4m", 3000usize),
        ("miss_am_qcif.y4m", 3000),
        ("akiyo_cif.y4m", 8000),
    ] {
        let f = first_frame(name).expect("sequence readable");
        let bytes = encode_texture(&f, DEFAULT_TEXTURE_QUALITY).unwrap();
        let g = decode_texture(&bytes, f.width(), f.height()).unwrap();
        println!(
            "{name}: {}x{} → {} bytes at quality {DEFAULT_TEXTURE_QUALITY}, PSNR Y {:.2} U {:.2} V {:.2} dB",
            f.width(),
            f.height(),
            bytes.len(),
            psnr(&f.y, &g.y),
            psnr(&f.u, &g.u),
            psnr(&f.v, &g.v)
        );
        assert!(bytes.len() <= budget, "{name}: {} > {budget}", bytes.len());
        assert!(psnr(&f.y, &g.y) > 28.0);
    }
}

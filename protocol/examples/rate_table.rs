//! Prints the rate-control table: for smooth and jerky synthetic trajectories (30 fps,
//! 6 pose + 8 AUs, 60 s) at 300, 600, 1000 and 2000 bit/s: mean rate, the largest 2-s
//! window against its limit, undershoot, skipped frames, mean knob, and the RMS
//! reconstruction error per parameter (rad for θ, pel for t, AU units).
//!
//! `cargo run --release -p facecodec-protocol --example rate_table`

use candide::{Auv, Model};
use facecodec_protocol::trajectories::{jerky, smooth};
use facecodec_protocol::*;

fn main() -> Result<()> {
    let model = Model::candide3();
    let fps = 30.0;
    let frames = 1800;
    let mut header = Header::new(&model, 176, 144, (30, 1), &Auv::TRACKED);
    header.base = vec![0.0; 6].into_iter().chain(vec![0.35; 8]).collect();
    for (name, traj) in [
        ("smooth", smooth(frames, fps, 8, 7)),
        ("jerky", jerky(frames, fps, 8, 11)),
    ] {
        println!("## {name}");
        println!("| target | mean bit/s | bits/frame | max 2-s window / limit | undershoot (capped) | coded/skip/refresh | mean q | RMS θh θv θr (mrad) | RMS th tv tr (pel) | RMS AU (×1e-3) |");
        println!("|---|---|---|---|---|---|---|---|---|---|");
        for target in [300.0, 600.0, 1000.0, 2000.0] {
            let (report, rms) = run(&header, &model, &traj, target, fps)?;
            let au: Vec<String> = rms[6..].iter().map(|v| format!("{:.0}", v * 1e3)).collect();
            println!(
                "| {target} | {:.0} | {:.1} | {} / {:.0} ({:.3}×target·2s) | {:.0} bits ({:.1} %; {:.0}) | {}/{}/{} | {:.1} | {:.1} {:.1} {:.1} | {:.2} {:.2} {:.2} | {} |",
                report.mean_bps,
                report.total_bits as f64 / report.frames as f64,
                report.max_window_bits,
                report.window_limit_bits,
                report.max_window_bits as f64 / (2.0 * target),
                report.undershoot_bits,
                100.0 * report.undershoot_bits / (target * report.seconds),
                report.capped_bits,
                report.coded_frames,
                report.skipped_frames,
                report.refresh_frames,
                report.mean_q,
                rms[0] * 1e3,
                rms[1] * 1e3,
                rms[2] * 1e3,
                rms[3],
                rms[4],
                rms[5],
                au.join(" ")
            );
        }
    }
    Ok(())
}

fn run(
    header: &Header,
    model: &Model,
    traj: &[Vec<f32>],
    target: f64,
    fps: f64,
) -> Result<(RateReport, Vec<f64>)> {
    let mut enc = ParameterEncoder::new(header, PacketConfig::for_rate(target, fps))?;
    let mut rc = RateController::new(RateConfig::new(target, fps));
    for x in traj {
        rc.encode(&mut enc, x)?;
    }
    rc.finish(&mut enc)?;
    let mut dec = ParameterDecoder::new(header, model)?;
    let out: Vec<Vec<f32>> = dec
        .push_all(&enc.take_packets())
        .iter()
        .filter_map(|e| e.frame_values().map(<[f32]>::to_vec))
        .collect();
    assert_eq!(out.len(), traj.len());
    let p = header.parameter_count();
    let rms: Vec<f64> = (0..p)
        .map(|k| {
            let s: f64 = traj
                .iter()
                .zip(&out)
                .map(|(a, b)| (a[k] as f64 - b[k] as f64).powi(2))
                .sum();
            (s / traj.len() as f64).sqrt()
        })
        .collect();
    let d: f64 = rms
        .iter()
        .zip(&header.quant.base_steps)
        .map(|(r, s)| (r / *s as f64).powi(2))
        .sum::<f64>()
        / p as f64;
    println!(
        "(mean of (RMS/base step)^2 over parameters: {:.1} dB)",
        10.0 * d.log10()
    );
    Ok((rc.report(), rms))
}

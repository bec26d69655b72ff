//! Rate control on synthetic trajectories (30 fps, 6 pose + 8 AUs, 20 s): the 2-s
//! window never exceeds 1.10 × target, the budget is used (no large undershoot), more
//! bits give smaller errors, and the decoder sees what the encoder reconstructed.

use candide::{Auv, Model};
use facecodec_protocol::trajectories::{jerky, smooth};
use facecodec_protocol::*;

struct Outcome {
    report: RateReport,
    rms: Vec<f64>,
}

fn run(traj: &[Vec<f32>], target: f64) -> Outcome {
    let model = Model::candide3();
    let fps = 30.0;
    let h = Header::new(&model, 176, 144, (30, 1), &Auv::TRACKED);
    let mut enc = ParameterEncoder::new(&h, PacketConfig::for_rate(target, fps)).unwrap();
    let mut rc = RateController::new(RateConfig::new(target, fps));
    // The windows are recomputed here from the packets' sizes, independently of the
    // controller's own bookkeeping.
    let mut slot_bits = Vec::new();
    let mut log = Vec::new();
    let mut take = |enc: &mut ParameterEncoder| -> u64 {
        let packets = enc.take_packets();
        let bits = packets
            .iter()
            .map(|p| p.to_bytes().unwrap().len() as u64 * 8)
            .sum();
        log.extend(packets);
        bits
    };
    for x in traj {
        rc.encode(&mut enc, x).unwrap();
        slot_bits.push(take(&mut enc));
    }
    let before = enc.frames_left_in_packet() as usize + 1;
    rc.finish(&mut enc).unwrap();
    let tail = take(&mut enc);
    // The last packet goes out at its planned slot (see RateController::finish).
    slot_bits.extend(std::iter::repeat_n(0, before));
    *slot_bits.last_mut().unwrap() += tail;
    let w = 60;
    let limit = 1.10 * target * 2.0;
    let max_window = slot_bits
        .windows(w)
        .map(|s| s.iter().sum::<u64>())
        .chain(std::iter::once(slot_bits.iter().take(w).sum()))
        .max()
        .unwrap();
    assert!(
        max_window as f64 <= limit,
        "target {target}: a 2-s window holds {max_window} bits > {limit}"
    );
    let report = rc.report();
    assert_eq!(
        report.max_window_bits, max_window,
        "controller's bookkeeping"
    );
    assert_eq!(report.window_violations, 0);

    let mut dec = ParameterDecoder::new(&h, &model).unwrap();
    let recon = enc.take_reconstructed();
    let out: Vec<Vec<f32>> = dec
        .push_all(&log)
        .iter()
        .filter_map(|e| e.frame_values().map(<[f32]>::to_vec))
        .collect();
    assert_eq!(out.len(), traj.len());
    for ((_, r), o) in recon.iter().zip(&out) {
        assert_eq!(r, o);
    }
    let rms = (0..h.parameter_count())
        .map(|k| {
            let s: f64 = traj
                .iter()
                .zip(&out)
                .map(|(a, b)| (a[k] as f64 - b[k] as f64).powi(2))
                .sum();
            (s / traj.len() as f64).sqrt()
        })
        .collect();
    Outcome { report, rms }
}

fn check_trajectory(name: &str, traj: &[Vec<f32>]) {
    let mut previous: Option<f64> = None;
    for target in [300.0, 600.0, 1000.0, 2000.0] {
        let o = run(traj, target);
        let r = &o.report;
        println!(
            "{name} {target} bit/s: mean {:.0} bit/s, {:.1} bits/frame, max window {} / {:.0}, \
             undershoot {:.1} %, skipped {}, mean q {:.1}, RMS θ {:.2} {:.2} {:.2} mrad, \
             t {:.3} {:.3} {:.3} pel, AU {:.4}",
            r.mean_bps,
            r.total_bits as f64 / r.frames as f64,
            r.max_window_bits,
            r.window_limit_bits,
            100.0 * r.undershoot_bits / (target * r.seconds),
            r.skipped_frames,
            r.mean_q,
            o.rms[0] * 1e3,
            o.rms[1] * 1e3,
            o.rms[2] * 1e3,
            o.rms[3],
            o.rms[4],
            o.rms[5],
            o.rms[6..].iter().sum::<f64>() / 8.0
        );
        // Never above the target on average, and most of the budget used.
        assert!(
            r.mean_bps <= target * 1.10,
            "{name} {target}: {}",
            r.mean_bps
        );
        assert!(
            r.mean_bps >= 0.80 * target,
            "{name} {target}: only {:.0} bit/s used",
            r.mean_bps
        );
        // More bits, less error (mean over parameters of RMS in units of the base step).
        let steps = QuantTable::default_for(176, 8).base_steps;
        let score: f64 = o.rms.iter().zip(&steps).map(|(r, s)| r / *s as f64).sum();
        if let Some(p) = previous {
            assert!(score < p, "{name} {target}: error {score} not below {p}");
        }
        previous = Some(score);
    }
}

#[test]
fn smooth_trajectory_meets_the_window_at_every_rate() {
    check_trajectory("smooth", &smooth(600, 30.0, 8, 21));
}

#[test]
fn jerky_trajectory_meets_the_window_at_every_rate() {
    check_trajectory("jerky", &jerky(600, 30.0, 8, 22));
}

/// A Refresh asked for (a receiver lost a packet) comes at the first frame the 2-s
/// window has room for, the frames before it skipped; the window still holds, and the
/// decoder that lost everything before resumes exactly at it.
#[test]
fn a_requested_refresh_comes_within_a_packet_and_keeps_the_window() {
    for target in [300.0, 1000.0] {
        requested_refresh(target);
    }
}

fn requested_refresh(target: f64) {
    let model = Model::candide3();
    let fps = 30.0;
    let h = Header::new(&model, 176, 144, (30, 1), &Auv::TRACKED);
    let traj = jerky(600, fps, Auv::TRACKED.len(), 5);
    let mut enc = ParameterEncoder::new(&h, PacketConfig::for_rate(target, fps)).unwrap();
    let mut rc = RateController::new(RateConfig::new(target, fps));
    let mut slot_bits = Vec::new();
    let mut refresh_at = Vec::new();
    let mut packets = Vec::new();
    for (n, x) in traj.iter().enumerate() {
        if n == 200 || n == 203 || n == 400 {
            rc.request_refresh();
        }
        rc.encode(&mut enc, x).unwrap();
        let out = enc.take_packets();
        for p in &out {
            if let Packet::Refresh(r) = p {
                refresh_at.push(r.frame_index);
            }
        }
        slot_bits.push(
            out.iter()
                .map(|p| p.to_bytes().unwrap().len() as u64 * 8)
                .sum::<u64>(),
        );
        packets.extend(out);
    }
    // One Refresh per request (the second came before the first went), soon after it.
    // The wait is for room in the window: at most about one packet interval (older
    // packets leave the window as the frames skip).
    let wait = PacketConfig::for_rate(target, fps).frames_per_packet as u64 + 10;
    let asked: Vec<u64> = refresh_at
        .iter()
        .copied()
        .filter(|&f| (200..200 + wait).contains(&f) || (400..400 + wait).contains(&f))
        .collect();
    assert_eq!(
        asked.len(),
        2,
        "{target} bit/s: refreshes at {refresh_at:?}"
    );
    let limit = 1.10 * target * 2.0;
    let worst = slot_bits
        .windows(60)
        .map(|w| w.iter().sum::<u64>())
        .max()
        .unwrap();
    assert!(
        worst as f64 <= limit,
        "{worst} bits in a 2-s window > {limit}"
    );
    assert_eq!(rc.report().window_violations, 0);
    // A decoder that lost every packet before the first requested Refresh is right
    // from it on.
    let mut dec = ParameterDecoder::new(&h, &model).unwrap();
    let mut full = ParameterDecoder::new(&h, &model).unwrap();
    let all: Vec<DecoderEvent> = packets.iter().flat_map(|p| full.push_packet(p)).collect();
    let from = packets
        .iter()
        .position(|p| matches!(p, Packet::Refresh(r) if r.frame_index == asked[0]))
        .unwrap();
    let after: Vec<DecoderEvent> = packets[from..]
        .iter()
        .flat_map(|p| dec.push_packet(p))
        .collect();
    let frames = |events: &[DecoderEvent]| -> Vec<(u64, Vec<f32>)> {
        events
            .iter()
            .filter_map(|e| match e {
                DecoderEvent::Frame { index, values, .. } if *index >= asked[0] => {
                    Some((*index, values.clone()))
                }
                _ => None,
            })
            .collect()
    };
    assert!(!frames(&all).is_empty());
    assert_eq!(frames(&after), frames(&all));
}

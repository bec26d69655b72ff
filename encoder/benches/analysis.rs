//! Analysis time per frame, each a full call from the raw frame to parameters
//! (pyramid and Sobel gradients included), per estimator, QCIF and CIF.

use candide::synthetic::SyntheticConfig;
use candide::{Auv, Model};
use criterion::{criterion_group, criterion_main, Criterion};
use facecodec_encoder::analysis::{estimator, AnalysisSetup, EstimatorKind};
use facecodec_tests::synth::generate;

fn bench_analysis(c: &mut Criterion) {
    let model = Model::candide3();
    for (name, w, h) in [("qcif", 176usize, 144usize), ("cif", 352, 288)] {
        let config = SyntheticConfig {
            frames: 30,
            supersample: 2,
            ..SyntheticConfig::default()
        };
        let seq = generate(&model, w, h, &config).unwrap();
        for (kind, units) in [
            (EstimatorKind::Paper, Auv::PAPER.to_vec()),
            (EstimatorKind::Dense, Auv::TRACKED.to_vec()),
        ] {
            let setup = AnalysisSetup {
                model: model.clone(),
                camera: seq.truth.camera,
                reference: seq.frames[0].clone(),
                calibration: seq.truth.base.clone(),
                units,
            };
            let mut est = estimator(kind, setup).unwrap();
            let mut k = 0usize;
            c.bench_function(&format!("analyse_{}_{name}", kind.name()), |b| {
                b.iter(|| {
                    // Cycle through the clip so every call sees real motion.
                    k = (k + 1) % seq.frames.len();
                    est.analyse(&seq.frames[k]).unwrap()
                })
            });
        }
    }
}

criterion_group!(benches, bench_analysis);
criterion_main!(benches);

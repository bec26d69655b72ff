//! The decoder's per-frame synthesis: a parameter vector to a whole 4:2:0 frame (the
//! state, the projection and the textured render), QCIF and CIF, on the synthetic
//! sequence's placement and motion.

use candide::synthetic::SyntheticConfig;
use candide::{Auv, Model};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use facecodec_protocol::Header;
use facecodec_synthesis::{parameter_vector, Synthesizer};
use facecodec_tests::synth::generate;

fn bench_synthesis(c: &mut Criterion) {
    let model = Model::candide3();
    let units = Auv::TRACKED.to_vec();
    for (name, w, h) in [("qcif", 176usize, 144usize), ("cif", 352, 288)] {
        let config = SyntheticConfig {
            frames: 30,
            ..SyntheticConfig::default()
        };
        let seq = generate(&model, w, h, &config).unwrap();
        let base = &seq.truth.base;
        let mut header = Header::new(&model, w as u32, h as u32, (30, 1), &units);
        header.camera = seq.truth.camera;
        header.model_scale = base.pose.scale;
        header.shape = base.shape.iter().map(|&v| v as f32).collect();
        header.base = parameter_vector(&model, base, &units);
        let mut synthesizer = Synthesizer::new(model.clone(), &header).unwrap();
        synthesizer.set_texture(seq.frames[0].clone()).unwrap();
        let values: Vec<Vec<f32>> = seq
            .truth
            .states
            .iter()
            .map(|s| parameter_vector(&model, s, &units))
            .collect();
        let mut k = 0usize;
        c.bench_function(&format!("synthesise_{name}"), |b| {
            b.iter(|| {
                // Cycle through the clip so every call draws another pose.
                k = (k + 1) % values.len();
                black_box(synthesizer.render(&values[k]).unwrap())
            })
        });
    }
}

criterion_group!(benches, bench_synthesis);
criterion_main!(benches);

//! Rendering one complete 4:2:0 frame with its mask (the decoder's per-frame cost).

use candide::{
    Auv, Camera, ChromaSiting, FaceState, Frame, Mask, Model, Plane, Pose, Renderer, ShapedFace,
    Texture,
};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use glam::{DVec2, DVec3};

fn texture(width: usize, height: usize) -> Frame {
    let plane = |w: usize, h: usize| {
        let data = (0..w * h)
            .map(|i| ((i % w) * 7 + (i / w) * 3) as u8)
            .collect();
        Plane::from_data(w, h, data).unwrap()
    };
    let (cw, ch) = (width.div_ceil(2), height.div_ceil(2));
    Frame::from_planes(plane(width, height), plane(cw, ch), plane(cw, ch)).unwrap()
}

fn bench_render(c: &mut Criterion) {
    let model = Model::candide3();
    for (name, w, h) in [("qcif", 176usize, 144usize), ("cif", 352, 288)] {
        let camera = Camera::for_frame(w as u32, h as u32, 1.0);
        // A head-and-shoulders framing: the face about half the frame height.
        let base = FaceState::neutral(
            &model,
            Pose {
                rotation: DVec3::ZERO,
                translation: DVec3::new(0.0, 0.05 * h as f64, 0.0),
                scale: 0.3 * h as f64,
            },
        );
        let mut state = base.clone();
        state.pose.rotation = DVec3::new(0.1, -0.15, 0.05);
        state.set_auv(&model, Auv::JawDrop, 0.5);
        state.set_auv(&model, Auv::BrowLowerer, 0.3);
        let face = ShapedFace::new(&model, &base.shape).unwrap();
        let source: Vec<DVec2> = face.project_positions(&camera, &base).unwrap();
        let target = face.project_state(&camera, &state).unwrap();
        let reference = texture(w, h);
        let mut renderer = Renderer::new(&model, w, h, ChromaSiting::Center);
        let mut out = reference.clone();
        let mut mask = Mask::new(w, h);
        renderer
            .render(&reference, &source, &target, &mut out, Some(&mut mask))
            .unwrap();
        eprintln!("{name}: face mask {} px of {}", mask.count(), w * h);
        c.bench_function(&format!("render_{name}_with_mask"), |b| {
            b.iter(|| {
                renderer
                    .render(
                        black_box(&reference),
                        &source,
                        &target,
                        &mut out,
                        Some(&mut mask),
                    )
                    .unwrap();
            })
        });
        // The same frame from the reference prepared once (what the decoder draws from).
        let texture = Texture::new(reference.clone());
        c.bench_function(&format!("render_{name}_with_mask_prepared"), |b| {
            b.iter(|| {
                renderer
                    .render_texture(
                        black_box(&texture),
                        &source,
                        &target,
                        &mut out,
                        Some(&mut mask),
                    )
                    .unwrap();
            })
        });
        c.bench_function(&format!("project_{name}"), |b| {
            b.iter(|| face.project_state(&camera, black_box(&state)).unwrap())
        });
    }
}

criterion_group!(benches, bench_render);
criterion_main!(benches);

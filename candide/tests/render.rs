//! The planar-textured renderer: exactness under a rotation about the optical axis,
//! the whole-picture rule, and the mouth fill.

use candide::quality::{psnr, psnr_masked};
use candide::{
    Auv, Camera, ChromaSiting, FaceState, Frame, Mask, Model, Plane, Pose, Renderer, ShapedFace,
    Texture,
};
use glam::{DVec2, DVec3};

/// A smooth, non-symmetric test texture (bilinear sampling is near exact on it).
fn texture(width: usize, height: usize) -> Frame {
    let plane = |w: usize, h: usize, s: f64, phase: f64| {
        let mut p = Plane::new(w, h, 0);
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f64 * s, y as f64 * s);
                let v = 128.0
                    + 50.0 * (xf / 9.0 + phase).sin() * (yf / 13.0).cos()
                    + 30.0 * ((xf + 2.0 * yf) / 23.0).sin();
                p.data[y * w + x] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
        p
    };
    let (cw, ch) = (width.div_ceil(2), height.div_ceil(2));
    Frame::from_planes(
        plane(width, height, 1.0, 0.0),
        plane(cw, ch, 2.0, 1.0),
        plane(cw, ch, 2.0, 2.0),
    )
    .unwrap()
}

fn setup(width: usize, height: usize) -> (Model, Camera, FaceState) {
    let model = Model::candide3();
    let f = width as f64;
    let camera = Camera {
        fx: f,
        fy: f,
        j0: (width as f64 - 1.0) / 2.0,
        i0: (height as f64 - 1.0) / 2.0,
        d: 1.2 * f,
    };
    let pose = Pose {
        rotation: DVec3::ZERO,
        translation: DVec3::ZERO,
        scale: 0.28 * height as f64,
    };
    let state = FaceState::neutral(&model, pose);
    (model, camera, state)
}

fn render(
    model: &Model,
    camera: &Camera,
    reference: &Frame,
    base: &FaceState,
    state: &FaceState,
) -> (Frame, Mask) {
    let face = ShapedFace::new(model, &base.shape).unwrap();
    let source: Vec<DVec2> = face.project_positions(camera, base).unwrap();
    let target = face.project_state(camera, state).unwrap();
    let mut renderer = Renderer::new(
        model,
        reference.width(),
        reference.height(),
        ChromaSiting::Center,
    );
    // The whole-picture rule is tested without the skirt, which warps the surroundings.
    renderer.set_skirt(false);
    let mut out = reference.clone();
    let mut mask = Mask::new(0, 0);
    renderer
        .render(reference, &source, &target, &mut out, Some(&mut mask))
        .unwrap();
    (out, mask)
}

#[test]
fn identity_render_is_the_reference() {
    let (model, camera, base) = setup(352, 288);
    let reference = texture(352, 288);
    let (out, mask) = render(&model, &camera, &reference, &base, &base);
    assert!(mask.count() > 5_000, "face covers {} px", mask.count());
    assert!(psnr(&out.y.data, &reference.y.data) > 55.0);
    assert!(psnr(&out.u.data, &reference.u.data) > 55.0);
}

#[test]
fn rotation_about_the_optical_axis_is_an_image_rotation() {
    let (w, h) = (352, 288);
    let (model, camera, base) = setup(w, h);
    let reference = texture(w, h);
    for degrees in [10.0f64, -25.0] {
        let mut state = base.clone();
        state.pose.rotation.z = degrees.to_radians();
        let (out, mask) = render(&model, &camera, &reference, &base, &state);
        // Model +θr turns x towards y (up); rows grow downward, so in (j, i) the image
        // turns by −θr: output (j, i) comes from the reference at R(+θr)·(J, I).
        let (s, c) = degrees.to_radians().sin_cos();
        let mut expected = Plane::new(w, h, 0);
        for i in 0..h {
            for j in 0..w {
                let (jj, ii) = (j as f64 - camera.j0, i as f64 - camera.i0);
                let sj = camera.j0 + c * jj - s * ii;
                let si = camera.i0 + s * jj + c * ii;
                expected.data[i * w + j] = (reference.y.sample(sj as f32, si as f32) + 0.5) as u8;
            }
        }
        let inside = psnr_masked(&out.y.data, &expected.data, &mask.data);
        println!(
            "rotation {degrees}°: {inside:.1} dB inside the mask ({} px)",
            mask.count()
        );
        assert!(inside >= 40.0, "{inside} dB");
        // Outside the mask the frame is the reference.
        let outside: Vec<u8> = mask.data.iter().map(|&m| 255 - m).collect();
        assert_eq!(
            psnr_masked(&out.y.data, &reference.y.data, &outside),
            candide::quality::PSNR_CAP_DB
        );
    }
}

#[test]
fn open_jaw_fills_the_mouth_dark() {
    let (w, h) = (176, 144);
    let (model, camera, base) = setup(w, h);
    let reference = Frame::filled(w, h, 200, 128, 128);
    let mut state = base.clone();
    state.set_auv(&model, Auv::JawDrop, 0.8);
    let (out, mask) = render(&model, &camera, &reference, &base, &state);
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let points = face.project_state(&camera, &state).unwrap();
    // Midway between inner upper lip (87) and inner lower lip (40): inside the opening.
    let mid = (points[87].position + points[40].position) / 2.0;
    let (x, y) = (mid.x.round() as usize, mid.y.round() as usize);
    assert!(
        points[40].position.y - points[87].position.y > 3.0,
        "the mouth opens"
    );
    assert_eq!(out.y.get(x, y), candide::MOUTH_INTERIOR_YUV[0]);
    assert_eq!(
        mask.data[y * w + x],
        255,
        "the mouth fill is part of the face mask"
    );
    // Closed mouth: no fill at all.
    let (closed, _) = render(&model, &camera, &reference, &base, &base);
    assert!(closed.y.data.iter().all(|&v| v == 200));
}

#[test]
fn bad_sizes_are_errors() {
    let (model, camera, base) = setup(64, 48);
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let target = face.project_state(&camera, &base).unwrap();
    let source: Vec<DVec2> = target.iter().map(|p| p.position).collect();
    let mut renderer = Renderer::new(&model, 64, 48, ChromaSiting::Center);
    let wrong = Frame::filled(32, 32, 0, 0, 0);
    let mut out = wrong.clone();
    assert!(renderer
        .render(&wrong, &source, &target, &mut out, None)
        .is_err());
    let reference = Frame::filled(64, 48, 0, 0, 0);
    assert!(renderer
        .render(&reference, &source[..10], &target[..10], &mut out, None)
        .is_err());
    // Vertices far outside the frame (or at the camera) are clipped, not a panic.
    let mut wild = target.clone();
    for p in wild.iter_mut().step_by(3) {
        p.position = DVec2::new(1e9, -1e9);
        p.depth = f64::NAN;
    }
    renderer
        .render(&reference, &source, &wild, &mut out, None)
        .unwrap();
}

#[test]
fn the_skirt_drags_the_surroundings_along() {
    let (w, h) = (176, 144);
    let (model, camera, base) = setup(w, h);
    let reference = texture(w, h);
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let source: Vec<DVec2> = face.project_positions(&camera, &base).unwrap();
    let mut moved = base.clone();
    moved.pose.translation.x += 6.0;
    let target = face.project_state(&camera, &moved).unwrap();
    let mut renderer = Renderer::new(&model, w, h, ChromaSiting::Center);
    let mut out = reference.clone();
    let mut mask = Mask::new(w, h);
    renderer
        .render(&reference, &source, &target, &mut out, Some(&mut mask))
        .unwrap();
    // Just outside the outline on the side the head moved to: the skirt shifted the
    // texture (not the reference), and the face mask does not include it.
    let right = (0..113)
        .filter(|&v| model.used_vertices[v])
        .map(|v| target[v].position.x)
        .fold(0.0, f64::max);
    let x = (right + 2.0).round() as usize;
    let y = (camera.i0.round()) as usize;
    assert_eq!(mask.data[y * w + x], 0);
    let changed = (y - 2..y + 3)
        .filter(|&yy| out.y.get(x, yy) != reference.y.get(x, yy))
        .count();
    assert!(changed >= 3, "skirt left the surroundings still");
    // Far away the frame is the reference.
    assert_eq!(out.y.get(2, 2), reference.y.get(2, 2));
    renderer.set_skirt(false);
    renderer
        .render(&reference, &source, &target, &mut out, Some(&mut mask))
        .unwrap();
    assert_eq!(out.y.get(x, y), reference.y.get(x, y));
}

/// A render limited to a luma region draws, inside it, exactly the whole render's luma
/// (the skirt and a turned, opened face included), and leaves the chroma alone.
#[test]
fn a_luma_region_render_is_the_whole_render_inside_the_region() {
    let (w, h) = (176, 144);
    let (model, camera, base) = setup(w, h);
    let reference = texture(w, h);
    let mut state = base.clone();
    state.pose.rotation = DVec3::new(0.2, -0.15, 0.1);
    state.pose.translation.x = 6.0;
    if let Some(jaw) = model.auv_position(Auv::JawDrop) {
        state.animation[jaw] = 0.6;
    }
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let source = face.project_positions(&camera, &base).unwrap();
    let target = face.project_state(&camera, &state).unwrap();
    let mut renderer = Renderer::new(&model, w, h, ChromaSiting::Center);
    let mut whole = reference.clone();
    renderer
        .render(&reference, &source, &target, &mut whole, None)
        .unwrap();
    assert!(
        psnr(&whole.y.data, &reference.y.data) < 40.0,
        "nothing moved"
    );
    for region in [[60, 40, 120, 110], [0, 0, 20, 143], [100, 70, 101, 71]] {
        renderer.set_luma_region(Some(region));
        let mut part = reference.clone();
        renderer
            .render(&reference, &source, &target, &mut part, None)
            .unwrap();
        renderer.set_luma_region(None);
        let [x0, y0, x1, y1] = region;
        for y in y0..=y1 {
            for x in x0..=x1 {
                assert_eq!(part.y.data[y * w + x], whole.y.data[y * w + x], "{x}, {y}");
            }
        }
        assert!(part.u == reference.u && part.v == reference.v);
    }
}

/// A prepared reference draws the frame, the mask and the region's luma the same bit
/// for bit as the frame it was prepared from: with the skirt, an open mouth, the face
/// partly out of the frame, the reference's border, an odd frame size.
#[test]
fn a_prepared_reference_draws_what_its_frame_draws() {
    let (w, h) = (175, 143);
    let (model, camera, base) = setup(w, h);
    let reference = texture(w, h);
    let texture = Texture::new(reference.clone());
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    // The reference's face centred, and near its corner (the skirt's texture beyond it).
    let mut cornered = base.clone();
    cornered.pose.translation = DVec3::new(-75.0, 60.0, 0.0);
    let sources = [&base, &cornered].map(|b| face.project_positions(&camera, b).unwrap());
    let mut renderer = Renderer::new(&model, w, h, ChromaSiting::Center);
    let poses = [
        (DVec3::new(0.2, -0.15, 0.1), DVec3::new(6.0, 0.0, 0.0), 0.6),
        (
            DVec3::new(-0.3, 0.4, -0.2),
            DVec3::new(-40.0, 30.0, 0.0),
            0.2,
        ),
        (
            DVec3::new(0.05, 0.9, 0.3),
            DVec3::new(70.0, -60.0, 0.0),
            1.0,
        ),
        (DVec3::ZERO, DVec3::new(0.0, 0.0, -40.0), 0.0),
    ];
    for ((rotation, translation, jaw), source) in poses
        .iter()
        .flat_map(|p| sources.iter().map(move |s| (*p, s)))
    {
        let mut state = base.clone();
        state.pose.rotation = rotation;
        state.pose.translation = translation;
        if let Some(j) = model.auv_position(Auv::JawDrop) {
            state.animation[j] = jaw;
        }
        let target = face.project_state(&camera, &state).unwrap();
        for region in [None, Some([50, 30, 120, 100]), Some([0, 0, 174, 3])] {
            renderer.set_luma_region(region);
            let (mut from_frame, mut prepared) = (reference.clone(), reference.clone());
            let (mut mask_frame, mut mask_prepared) = (Mask::new(0, 0), Mask::new(0, 0));
            renderer
                .render(
                    &reference,
                    source,
                    &target,
                    &mut from_frame,
                    Some(&mut mask_frame),
                )
                .unwrap();
            renderer
                .render_texture(
                    &texture,
                    source,
                    &target,
                    &mut prepared,
                    Some(&mut mask_prepared),
                )
                .unwrap();
            assert!(
                from_frame == prepared,
                "{rotation} {translation} {region:?}"
            );
            assert!(
                mask_frame == mask_prepared,
                "{rotation} {translation} {region:?}"
            );
            if region.is_none() {
                assert!(
                    psnr(&from_frame.y.data, &reference.y.data) < 40.0,
                    "nothing moved"
                );
            }
        }
        renderer.set_luma_region(None);
    }
}

/// An empty frame is drawn without a panic, with a luma region as without.
#[test]
fn an_empty_frame_is_drawn_with_or_without_a_luma_region() {
    let (model, camera, base) = setup(176, 144);
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let source = face.project_positions(&camera, &base).unwrap();
    let target = face.project_state(&camera, &base).unwrap();
    let mut renderer = Renderer::new(&model, 0, 0, ChromaSiting::Center);
    let reference = Frame::filled(0, 0, 0, 128, 128);
    for region in [None, Some([0, 0, 10, 10])] {
        renderer.set_luma_region(region);
        let mut out = reference.clone();
        renderer
            .render(&reference, &source, &target, &mut out, None)
            .unwrap();
        assert_eq!(out, reference);
    }
}

/// The right eye of a skin-coloured reference (200) painted dark between its lids (30)
/// and with a dark row of lashes (60) between the lid's crease (19) and margin (21);
/// rendered shut (eyes closed = 1) with the closing lids on or off.
fn shut_eye(closing_lids: bool) -> (Frame, Vec<candide::ImagePoint>) {
    let (w, h) = (704, 576);
    let (model, camera, base) = setup(w, h);
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let open = face.project_state(&camera, &base).unwrap();
    let mut reference = Frame::filled(w, h, 200, 128, 128);
    let (x0, x1) = (open[23].position.x.ceil(), open[20].position.x.floor());
    for y in (open[19].position.y.round() as usize)..=(open[22].position.y.round() as usize) {
        for x in (x0 as usize)..=(x1 as usize) {
            let lashes = (y as f64) < open[21].position.y;
            reference.y.data[y * w + x] = if lashes { 60 } else { 30 };
        }
    }
    let mut state = base.clone();
    state.set_auv(&model, Auv::EyesClosed, 1.0);
    let source: Vec<DVec2> = face.project_positions(&camera, &base).unwrap();
    let target = face.project_state(&camera, &state).unwrap();
    let mut renderer = Renderer::new(&model, w, h, ChromaSiting::Center);
    renderer.set_skirt(false);
    renderer.set_closing_lids(closing_lids);
    let mut out = reference.clone();
    renderer
        .render(&reference, &source, &target, &mut out, None)
        .unwrap();
    (out, open)
}

#[test]
fn a_shut_eye_is_drawn_as_lid_skin_over_the_eyeball() {
    // The upper half of the open eye: covered by the closed upper lid.
    let mean_upper_half = |out: &Frame, open: &[candide::ImagePoint]| {
        let (top, bottom) = (open[21].position.y, open[22].position.y);
        let (x0, x1) = (open[105].position.x, open[97].position.x);
        let mut values = Vec::new();
        for y in (top.ceil() as usize)..((top + bottom) / 2.0).floor() as usize {
            for x in (x0.ceil() as usize)..=(x1.floor() as usize) {
                values.push(out.y.data[y * out.width() + x] as f64);
            }
        }
        assert!(values.len() > 20, "{} pixels", values.len());
        values.iter().sum::<f64>() / values.len() as f64
    };
    let (with_lids, open) = shut_eye(true);
    let (without, _) = shut_eye(false);
    let (lid, old) = (
        mean_upper_half(&with_lids, &open),
        mean_upper_half(&without, &open),
    );
    // Plain texturing stretches the lashes and shows the eyeball through the lid; the
    // closing lids (SPEC §4.10) draw the reference's skin above the lashes there.
    assert!(old < 110.0, "plain texturing: {old}");
    assert!(lid > 130.0, "closing lids: {lid}");
}

#[test]
fn closing_lids_leave_an_open_eye_alone() {
    let (w, h) = (352, 288);
    let (model, camera, base) = setup(w, h);
    let reference = texture(w, h);
    let mut state = base.clone();
    state.pose.rotation = DVec3::new(0.05, -0.1, 0.02);
    state.set_auv(&model, Auv::JawDrop, 0.3);
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let source: Vec<DVec2> = face.project_positions(&camera, &base).unwrap();
    let target = face.project_state(&camera, &state).unwrap();
    let [plain, lids] = [false, true].map(|on| {
        let mut renderer = Renderer::new(&model, w, h, ChromaSiting::Center);
        renderer.set_closing_lids(on);
        let mut out = reference.clone();
        renderer
            .render(&reference, &source, &target, &mut out, None)
            .unwrap();
        out
    });
    // The eyeball's depth bias changes no visible pixel where no lid passes over it.
    assert_eq!(plain, lids);
}

/// A head moved far from its reference pose: the reference's own face must not show a
/// second time where it was, and the skirt must not drag it across the frame. Ring 2
/// follows the head past the skirt's slack, and what it uncovers is the background
/// around the face, filled in.
#[test]
fn a_head_far_from_its_reference_pose_leaves_no_second_face() {
    let (w, h) = (176, 144);
    let (model, camera, base) = setup(w, h);
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let source: Vec<DVec2> = face.project_positions(&camera, &base).unwrap();
    let outline: Vec<DVec2> = model.boundary_loops[0]
        .iter()
        .map(|&i| source[i as usize])
        .collect();
    let centre = outline.iter().sum::<DVec2>() / outline.len() as f64;
    // The reference: a flat background (60) and a bright face (220) out to 1.4 times
    // the outline's reach, in all three planes.
    let inside = |p: DVec2| {
        let q = centre + (p - centre) / 1.4;
        let mut odd = false;
        for (k, a) in outline.iter().enumerate() {
            let b = outline[(k + 1) % outline.len()];
            if (a.y > q.y) != (b.y > q.y) && q.x < a.x + (q.y - a.y) / (b.y - a.y) * (b.x - a.x) {
                odd = !odd;
            }
        }
        odd
    };
    let mut reference = Frame::filled(w, h, 60, 60, 60);
    for y in 0..h {
        for x in 0..w {
            if inside(DVec2::new(x as f64, y as f64)) {
                reference.y.data[y * w + x] = 220;
                let (cx, cy) = (x / 2, y / 2);
                reference.u.data[cy * reference.u.width + cx] = 220;
                reference.v.data[cy * reference.v.width + cx] = 220;
            }
        }
    }
    let mut moved = base.clone();
    let mut renderer = Renderer::new(&model, w, h, ChromaSiting::Center);
    let texture = Texture::new(reference.clone());
    let mut out = reference.clone();
    let mut far = 0;
    let bright = |f: &Frame| f.y.data.iter().filter(|&&v| v > 140).count();
    for step in [0.0, 20.0, 70.0, 75.0] {
        moved.pose.translation.x = base.pose.translation.x + step;
        let target = face.project_state(&camera, &moved).unwrap();
        let now = model.boundary_loops[0]
            .iter()
            .map(|&i| target[i as usize].position)
            .sum::<DVec2>()
            / outline.len() as f64;
        renderer
            .render_texture(&texture, &source, &target, &mut out, None)
            .unwrap();
        let (x, y) = (centre.x.round() as usize, centre.y.round() as usize);
        let shift = now.x - centre.x;
        if shift.abs() < 1.0 {
            // Not moved: the face is drawn where it was.
            assert_eq!(out.y.get(x, y), 220);
            continue;
        }
        // The face's own width (its outline's extent) beside the shift.
        let width = outline.iter().map(|p| p.x).fold(f64::MIN, f64::max)
            - outline.iter().map(|p| p.x).fold(f64::MAX, f64::min);
        if shift > 1.4 * width {
            far += 1;
            // The old place of the face is the background again, in every plane.
            for (what, v) in [
                ("Y", out.y.get(x, y)),
                ("U", out.u.get(x / 2, y / 2)),
                ("V", out.v.get(x / 2, y / 2)),
            ] {
                assert!(
                    v.abs_diff(60) <= 20,
                    "{what} {v} at the old face centre with the head {shift:.0} pels away"
                );
            }
            // The face moved whole: no more of the picture is face than in the reference
            // (a skirt held at its reference place smeared it over the gap).
            assert!(
                bright(&out) <= bright(&reference) + bright(&reference) / 10,
                "{} face pixels drawn, the reference has {}",
                bright(&out),
                bright(&reference)
            );
        }
    }
    assert!(far >= 2, "the head never moved far");
}

/// A prepared texture drawn by renderers of two chroma sitings gives each the picture
/// it draws from the frame: the cleared background is made for the siting drawing it.
#[test]
fn a_cleared_background_is_made_for_the_siting_drawing_it() {
    let (w, h) = (176, 144);
    let (model, camera, base) = setup(w, h);
    let reference = texture(w, h);
    let prepared = Texture::new(reference.clone());
    let face = ShapedFace::new(&model, &base.shape).unwrap();
    let source: Vec<DVec2> = face.project_positions(&camera, &base).unwrap();
    let mut far = base.clone();
    far.pose.translation.x += 75.0;
    let target = face.project_state(&camera, &far).unwrap();
    for siting in [
        ChromaSiting::Center,
        ChromaSiting::Left,
        ChromaSiting::Center,
    ] {
        let mut renderer = Renderer::new(&model, w, h, siting);
        let (mut from_frame, mut from_texture) = (reference.clone(), reference.clone());
        renderer
            .render(&reference, &source, &target, &mut from_frame, None)
            .unwrap();
        renderer
            .render_texture(&prepared, &source, &target, &mut from_texture, None)
            .unwrap();
        assert!(from_frame == from_texture, "{siting:?}");
        assert!(from_frame != reference, "nothing drawn");
    }
}

//! Analytic Jacobians of projected vertices against central finite differences, and
//! against the paper's flow coefficients (eq. 28-29) at zero rotation.

use candide::{Auv, Camera, FaceState, Model, Pose, ShapedFace};
use glam::{DVec2, DVec3};

fn setup() -> (Model, Camera) {
    (
        Model::candide3(),
        Camera {
            fx: 354.0,
            fy: 333.0,
            j0: 175.5,
            i0: 143.5,
            d: 400.0,
        },
    )
}

fn projected(face: &ShapedFace, camera: &Camera, state: &FaceState, vertex: usize) -> DVec2 {
    face.project_state(camera, state).unwrap()[vertex].position
}

#[test]
fn jacobians_match_finite_differences() {
    let (model, camera) = setup();
    let mut shape = vec![0.0; 14];
    shape[0] = 0.1;
    shape[10] = -0.05;
    let face = ShapedFace::new(&model, &shape).unwrap();
    let poses = [
        Pose {
            rotation: DVec3::new(0.1, -0.2, 0.05),
            translation: DVec3::new(5.0, -3.0, 10.0),
            scale: 60.0,
        },
        Pose {
            rotation: DVec3::new(-0.35, 0.3, -0.25),
            translation: DVec3::new(-12.0, 8.0, -20.0),
            scale: 80.0,
        },
    ];
    let units: Vec<usize> = Auv::ALL
        .iter()
        .map(|&a| model.auv_position(a).unwrap())
        .collect();
    for pose in poses {
        let mut state = FaceState::neutral(&model, pose);
        state.shape = shape.clone();
        state.set_auv(&model, Auv::JawDrop, 0.4);
        state.set_auv(&model, Auv::BrowLowerer, 0.3);
        state.set_auv(&model, Auv::LipStretcher, 0.2);
        let mut worst: f64 = 0.0;
        for vertex in (0..113).filter(|&v| model.used_vertices[v]) {
            let j = face
                .jacobian(&camera, &state.pose, &state.animation, vertex, &units)
                .unwrap();
            let mut check = |analytic: DVec2, perturb: &dyn Fn(&mut FaceState, f64), h: f64| {
                let mut plus = state.clone();
                perturb(&mut plus, h);
                let mut minus = state.clone();
                perturb(&mut minus, -h);
                let numeric = (projected(&face, &camera, &plus, vertex)
                    - projected(&face, &camera, &minus, vertex))
                    / (2.0 * h);
                let err = (numeric - analytic).length() / (1.0 + numeric.length());
                worst = worst.max(err);
                assert!(
                    err < 1e-6,
                    "vertex {vertex}: analytic {analytic:?} numeric {numeric:?}"
                );
            };
            for axis in 0..3 {
                check(j.pose[axis], &|s, h| s.pose.rotation[axis] += h, 1e-6);
                check(
                    j.pose[3 + axis],
                    &|s, h| s.pose.translation[axis] += h,
                    1e-4,
                );
            }
            check(j.scale, &|s, h| s.pose.scale += h, 1e-5);
            for (k, &u) in units.iter().enumerate() {
                check(j.units[k], &|s, h| s.animation[u] += h, 1e-6);
            }
        }
        assert!(worst < 1e-6);
    }
}

#[test]
fn zero_rotation_jacobian_is_the_papers_flow() {
    let (model, camera) = setup();
    let face = ShapedFace::new(&model, &[0.0; 14]).unwrap();
    let pose = Pose {
        rotation: DVec3::ZERO,
        translation: DVec3::ZERO,
        scale: 70.0,
    };
    let state = FaceState::neutral(&model, pose);
    let jaw = model.auv_position(Auv::JawDrop).unwrap();
    let jaw_unit = &model.animation_units[jaw];
    for vertex in [5usize, 8, 10, 20, 53, 87] {
        let j = face
            .jacobian(&camera, &pose, &state.animation, vertex, &[jaw])
            .unwrap();
        let x = pose.scale * model.vertices[vertex];
        let z = camera.d - x.z;
        let p = camera.project(x).position;
        let (jj, ii) = (p.x - camera.j0, p.y - camera.i0);
        let (fx, fy, r) = (camera.fx, camera.fy, x.z);
        // Eq. (28)-(29): (u_j, u_i) for Θh, Θv, Θr, th, tv, tr.
        let table = [
            DVec2::new(-jj * ii / fy, fy * r / z - ii * ii / fy),
            DVec2::new(fx * r / z - jj * jj / fx, -jj * ii / fx),
            DVec2::new(fx * ii / fy, -fy * jj / fx),
            DVec2::new(fx / z, 0.0),
            DVec2::new(0.0, -fy / z),
            DVec2::new(jj / z, ii / z),
        ];
        for k in 0..6 {
            assert!(
                (j.pose[k] - table[k]).length() < 1e-9,
                "vertex {vertex} param {k}: {:?} vs {:?}",
                j.pose[k],
                table[k]
            );
        }
        // Eq. (13)-(14) with Δ scaled by m (eq. 2).
        let delta = jaw_unit
            .displacements
            .iter()
            .find(|(v, _)| *v as usize == vertex)
            .map_or(DVec3::ZERO, |&(_, d)| d * pose.scale);
        let flow = DVec2::new(
            (jj * delta.z + fx * delta.x) / z,
            (ii * delta.z - fy * delta.y) / z,
        );
        assert!((j.units[0] - flow).length() < 1e-9);
    }
}

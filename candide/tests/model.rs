//! The embedded Candide-3.1.6 model against independent sources: the paper's Tab. 1-2
//! and `shared/docs/candide3-format.md` (values typed in here, not read from the file).

use candide::{Auv, Fapu, Model};
use glam::DVec3;

fn unit_vectors(model: &Model, auv: Auv) -> Vec<(u16, DVec3)> {
    let position = model.auv_position(auv).expect("unit present");
    model.animation_units[position].displacements.clone()
}

fn assert_vectors(got: &[(u16, DVec3)], want: &[(u16, [f64; 3])]) {
    for &(v, d) in want {
        let found = got
            .iter()
            .find(|(g, _)| *g == v)
            .unwrap_or_else(|| panic!("vertex {v} missing"));
        let d = DVec3::from_array(d);
        assert!(
            (found.1 - d).abs().max_element() < 1e-9,
            "vertex {v}: {:?} != {d:?}",
            found.1
        );
    }
}

#[test]
fn counts_and_version() {
    let m = Model::candide3();
    assert_eq!(m.vertex_count(), 113);
    assert_eq!(m.faces.len(), 184);
    assert_eq!(m.animation_units.len(), 65);
    assert_eq!(m.shape_units.len(), 14);
    assert_eq!(m.version, "Candide-3.1.6");
    assert!(
        m.header.iter().any(|l| l.contains("Ahlberg")),
        "attribution kept"
    );
    let unused: Vec<usize> = (0..113).filter(|&v| !m.used_vertices[v]).collect();
    assert_eq!(unused, vec![4, 35, 36, 37, 38, 39, 41, 42, 43]);
}

#[test]
fn au_list_position_is_not_the_auv_number() {
    let m = Model::candide3();
    assert_eq!(m.auv_position(Auv::UpperLipRaiser), Some(0));
    assert_eq!(m.auv_position(Auv::JawDrop), Some(1));
    assert_eq!(m.auv_position(Auv::BrowLowerer), Some(3));
    assert_eq!(m.auv_position(Auv::LipCornerDepressor), Some(4));
    assert_eq!(m.auv_position(Auv::UpperLidRaiser), Some(10));
    assert_eq!(m.animation_units[11].name, "FAP 3 open_jaw");
    assert_eq!(m.animation_units[11].fapu.as_deref(), Some("MNS"));
    assert_eq!(m.shape_units[13].name, "Chin width");
}

#[test]
fn upper_lip_raiser_equals_paper_table_1() {
    let m = Model::candide3();
    let got = unit_vectors(&m, Auv::UpperLipRaiser);
    // Tab. 1 of Mihalík & Michalčin 2007 ("Raising upper lip").
    let paper = [
        (7, [0.0, 0.086957, 0.021739]),
        (33, [0.0, 0.065217, 0.021739]),
        (66, [0.0, 0.065217, 0.021739]),
        (79, [0.0, 0.05, 0.021739]),
        (80, [0.0, 0.05, 0.021739]),
        (81, [0.0, 0.05, 0.021739]),
        (82, [0.0, 0.05, 0.021739]),
        (87, [0.0, 0.065217, 0.021739]),
    ];
    assert_vectors(&got, &paper);
    // The file adds the inner lip corners (format doc §9).
    assert_vectors(&got, &[(88, [0.0, 0.02, 0.0]), (89, [0.0, 0.02, 0.0])]);
    assert_eq!(got.len(), 10);
}

#[test]
fn jaw_drop_equals_paper_table_2() {
    let m = Model::candide3();
    let got = unit_vectors(&m, Auv::JawDrop);
    // Tab. 2 ("Dropping of jaw").
    let paper = [
        (40, [0.0, -0.26, -0.05]),
        (8, [0.0, -0.26, -0.05]),
        (9, [0.0, -0.26, -0.1]),
        (10, [0.0, -0.13, -0.15]),
        (32, [0.0, -0.15, -0.13]),
        (65, [0.0, -0.15, -0.13]),
        (83, [0.0, -0.2, -0.05]),
        (84, [0.0, -0.2, -0.05]),
        (85, [0.0, -0.2, -0.05]),
        (86, [0.0, -0.2, -0.05]),
    ];
    assert_vectors(&got, &paper);
    assert_vectors(&got, &[(88, [0.0, -0.02, 0.0]), (89, [0.0, -0.02, 0.0])]);
    assert_eq!(got.len(), 12);
}

#[test]
fn brow_lowerer_equals_format_notes() {
    let m = Model::candide3();
    let got = unit_vectors(&m, Auv::BrowLowerer);
    // candide3-format.md §7.1, AUV3.
    let doc = [
        (17, [-0.130435, -0.130435, 0.0]),
        (16, [-0.086957, -0.130435, 0.017391]),
        (18, [-0.086957, -0.130435, 0.017391]),
        (15, [0.0, -0.065217, 0.0]),
        (50, [0.130435, -0.130435, 0.0]),
        (49, [0.086957, -0.130435, 0.017391]),
        (51, [0.086957, -0.130435, 0.017391]),
        (48, [0.0, -0.065217, 0.0]),
        (21, [0.0, -0.034783, 0.0]),
        (54, [0.0, -0.034783, 0.0]),
        (67, [0.0, -0.026087, 0.0]),
        (69, [0.0, -0.026087, 0.0]),
        (71, [0.0, -0.026087, 0.0]),
        (73, [0.0, -0.026087, 0.0]),
    ];
    assert_vectors(&got, &doc);
    assert_eq!(got.len(), 14);
}

#[test]
fn mesh_topology() {
    let m = Model::candide3();
    assert_eq!(m.boundary_loops.len(), 2);
    let mut mouth = m.mouth_loop().unwrap().to_vec();
    mouth.sort_unstable();
    assert_eq!(mouth, vec![40, 81, 82, 83, 84, 87, 88, 89]);
    let mut outline = m.boundary_loops[0].clone();
    outline.sort_unstable();
    let mut want = vec![
        0, 11, 12, 14, 29, 28, 30, 32, 10, 65, 63, 61, 62, 47, 45, 44,
    ];
    want.sort_unstable();
    assert_eq!(outline, want);
    // Coincident lip vertices stay separate vertices.
    assert_eq!(m.vertices[81], m.vertices[83]);
    assert_eq!(m.vertices[87], m.vertices[40]);
}

#[test]
fn axes_and_symmetry() {
    let m = Model::candide3();
    assert!(m.vertices[0].y > 1.0 && m.vertices[10].y < -0.8, "+y up");
    let nose = m.vertices[5];
    assert!(
        m.vertices.iter().all(|v| v.z <= nose.z + 1e-12),
        "+z to the viewer"
    );
    assert!(m.vertices[20].x > 0.0, "+x is the subject's left");
    for v in &m.vertices {
        let mirror = DVec3::new(-v.x, v.y, v.z);
        assert!(m.vertices.iter().any(|w| (*w - mirror).length() < 1e-9));
    }
}

#[test]
fn fapu_values() {
    let m = Model::candide3();
    let close = |f: Fapu, want: f64| {
        let got = m.fapu(f).unwrap();
        assert!((got - want).abs() < 1e-6, "{f:?}: {got} != {want}");
    };
    close(Fapu::MouthWidth, 0.492);
    close(Fapu::MouthNoseSeparation, 0.196);
    close(Fapu::EyeNoseSeparation, 0.4225);
    close(Fapu::EyeSeparation, 0.613);
    close(Fapu::IrisDiameter, 0.085);
}

#[test]
fn crlf_latin1_copy_reads_the_same() {
    let m = Model::candide3();
    let text = candide::CANDIDE3_WFM;
    let mut other = Vec::new();
    for &b in text {
        if b == b'\n' {
            other.extend_from_slice(b"\r\n");
        } else {
            other.push(b);
        }
    }
    let other = Model::from_wfm(&other).unwrap();
    assert_eq!(other.vertices, m.vertices);
    assert_eq!(other.animation_units, m.animation_units);
    assert_eq!(other.fingerprint(), m.fingerprint());
}

#[test]
fn deformation_adds_units() {
    let m = Model::candide3();
    let shaped = m.shaped(&[0.0; 14]).unwrap();
    let mut animation = vec![0.0; 65];
    animation[m.auv_position(Auv::JawDrop).unwrap()] = 0.5;
    let mut out = Vec::new();
    m.animate(&shaped, &animation, &mut out).unwrap();
    assert!((out[10].y - (m.vertices[10].y - 0.065)).abs() < 1e-12);
    assert!(m.animate(&shaped, &[0.0; 3], &mut out).is_err());
}

//! Following a face from a region of interest that another tracker gave: the mesh
//! settles onto the face even where that region is well off it.

use facecodec_facemesh::{FaceTracker, TrackerOptions};
use facecodec_tests::{fixture, moved_left};
use facecodec_video::read_all;

#[test]
fn a_followed_region_well_off_the_face_settles_onto_it() {
    let (format, frames) = read_all(fixture("carphone_clip_qcif.y4m")).unwrap();
    let mut tracker = FaceTracker::new(TrackerOptions {
        format,
        ..TrackerOptions::default()
    })
    .unwrap();
    let before = tracker
        .track(&frames[0])
        .unwrap()
        .expect("a face in frame 0");
    // 30 pels: 60 % of the face's width at QCIF (one mesh run from the old region lands
    // about halfway).
    let dx = 30;
    let moved = moved_left(&frames[0], dx);
    tracker.reset();
    let detected = tracker
        .track(&moved)
        .unwrap()
        .expect("the detector finds it");
    assert!(detected.detection.is_some());
    tracker.follow(before.roi);
    let followed = tracker.track(&moved).unwrap().expect("followed, a face");
    assert!(followed.detection.is_none(), "followed, not detected");
    let mean_distance = |a: &[glam::DVec3], b: &[glam::DVec3], shift: f64| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p.truncate() - q.truncate() - glam::DVec2::new(shift, 0.0)).length())
            .sum::<f64>()
            / a.len() as f64
    };
    let off_detected = mean_distance(&followed.landmarks, &detected.landmarks, 0.0);
    let off_moved = mean_distance(&followed.landmarks, &before.landmarks, -(dx as f64));
    assert!(
        off_detected < 1.0,
        "{off_detected:.2} pels from the detected mesh"
    );
    assert!(off_moved < 1.5, "{off_moved:.2} pels from the moved mesh");
}

//! Detection and mesh together, as in MediaPipe's face-mesh graph: detect when there is
//! no region of interest, else follow the previous frame's landmarks; detect again when
//! the face flag drops.

use crate::detector::{Detection, FaceDetector};
use crate::error::Result;
use crate::mesh::{FaceMesh, MeshResult, Roi};
use candide::Frame;
use facecodec_video::VideoFormat;
use glam::DVec3;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerOptions {
    /// The video the frames come from (its pixel aspect and chroma siting matter).
    pub format: VideoFormat,
    /// A mesh whose face flag is below this is no face (MediaPipe: 0.5).
    pub min_face_flag: f32,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            format: VideoFormat::new(0, 0, (30, 1)),
            min_face_flag: 0.5,
        }
    }
}

/// The face found in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedFace {
    /// 468 landmarks in frame pixels (see [`MeshResult::landmarks`]).
    pub landmarks: Vec<DVec3>,
    pub face_flag: f32,
    pub roi: Roi,
    /// The detection the ROI came from, when the detector ran for this frame.
    pub detection: Option<Detection>,
}

/// Detector + mesh with the tracking ROI carried from frame to frame.
pub struct FaceTracker {
    detector: FaceDetector,
    mesh: FaceMesh,
    pub options: TrackerOptions,
    roi: Option<Roi>,
    /// The ROI was given ([`Self::follow`]), not found on the previous frame.
    given: bool,
}

/// At most this many mesh runs settle a given ROI onto the face.
const MAX_FOLLOW_RUNS: usize = 5;

/// A given ROI has settled once the landmarks' ROI moves less than this part of its side.
const FOLLOW_SETTLED: f64 = 0.05;

impl FaceTracker {
    /// Loads both networks (once; tract's optimisation of each takes tens of ms).
    /// The mesh loads on a second thread beside the detector: the start-up's wall time
    /// is that of the larger one (measured: a 5-frame encode 141 → 102 ms wall, median
    /// of 15 pairs), the CPU time about the same (1.05). Where no thread can be started, one after
    /// the other. A panic in tract while loading the mesh comes back as
    /// [`FaceMeshError::Model`](crate::FaceMeshError::Model) with its message.
    pub fn new(options: TrackerOptions) -> Result<FaceTracker> {
        let (detector, mesh) = std::thread::scope(|scope| {
            // The main thread's stack size, not a spawned thread's 2 MiB: tract's
            // optimiser recurses over the graph.
            let mesh = std::thread::Builder::new()
                .name("facemesh-load".into())
                .stack_size(8 << 20)
                .spawn_scoped(scope, FaceMesh::new);
            let detector = FaceDetector::new();
            let mesh = match mesh {
                Ok(handle) => handle.join().unwrap_or_else(|panic| {
                    let message = panic
                        .downcast_ref::<&str>()
                        .map(|m| m.to_string())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "a panic without a message".into());
                    Err(crate::FaceMeshError::Model {
                        model: "face mesh",
                        message: format!("its loading thread panicked: {message}"),
                    })
                }),
                Err(_) => FaceMesh::new(),
            };
            (detector, mesh)
        });
        Ok(FaceTracker {
            detector: detector?,
            mesh: mesh?,
            options,
            roi: None,
            given: false,
        })
    }

    pub fn detector(&self) -> &FaceDetector {
        &self.detector
    }

    pub fn mesh(&self) -> &FaceMesh {
        &self.mesh
    }

    /// Forgets the tracking ROI, so that the next frame runs the detector.
    pub fn reset(&mut self) {
        self.roi = None;
        self.given = false;
    }

    /// Looks for the face in `roi` at the next frame (where another tracker last saw
    /// it), as from the previous frame's landmarks, and runs the mesh again from its
    /// own landmarks until their ROI stops moving: the network pulls an ROI that is off
    /// the face only part of the way towards it (measured on the carphone clip shifted
    /// by 30 pels, 60 % of the face's width: 15, 27, then 30 pels), with a face flag of
    /// 1 all the same. The detector runs only if the mesh finds no face there.
    pub fn follow(&mut self, roi: Roi) {
        self.roi = Some(roi);
        self.given = true;
    }

    /// Whether the next call will follow landmarks (true) or detect (false).
    pub fn is_tracking(&self) -> bool {
        self.roi.is_some()
    }

    /// The face in this frame, or None when there is none.
    pub fn track(&mut self, frame: &Frame) -> Result<Option<TrackedFace>> {
        let format = self.options.format;
        if let Some(roi) = self.roi {
            let mut result = self.mesh.run(frame, &format, &roi)?;
            if result.face_flag >= self.options.min_face_flag {
                if std::mem::take(&mut self.given) {
                    result = self.settle(frame, result)?;
                }
                return Ok(Some(self.accept(result, None)));
            }
            // Lost while tracking: the face may have moved out of the ROI; detect afresh.
            self.roi = None;
            self.given = false;
        }
        let detections = self.detector.detect(frame, &format)?;
        let Some(best) = detections.first().copied() else {
            return Ok(None);
        };
        let roi = Roi::from_detection(&best, &format);
        let result = self.mesh.run(frame, &format, &roi)?;
        if result.face_flag < self.options.min_face_flag {
            return Ok(None);
        }
        Ok(Some(self.accept(result, Some(best))))
    }

    /// The mesh run again from its own landmarks until their ROI stops moving (see
    /// [`Self::follow`]); the last result that still saw a face.
    fn settle(&self, frame: &Frame, mut result: MeshResult) -> Result<MeshResult> {
        let format = self.options.format;
        for _ in 1..MAX_FOLLOW_RUNS {
            let Some(next) = Roi::from_landmarks(&result.landmarks, &format) else {
                break;
            };
            if (next.centre - result.roi.centre).length() < FOLLOW_SETTLED * result.roi.side {
                break;
            }
            let again = self.mesh.run(frame, &format, &next)?;
            if again.face_flag < self.options.min_face_flag {
                break;
            }
            result = again;
        }
        Ok(result)
    }

    fn accept(&mut self, result: MeshResult, detection: Option<Detection>) -> TrackedFace {
        self.roi = Roi::from_landmarks(&result.landmarks, &self.options.format);
        TrackedFace {
            landmarks: result.landmarks,
            face_flag: result.face_flag,
            roi: result.roi,
            detection,
        }
    }
}

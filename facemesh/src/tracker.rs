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
}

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
    }

    /// Whether the next call will follow landmarks (true) or detect (false).
    pub fn is_tracking(&self) -> bool {
        self.roi.is_some()
    }

    /// The face in this frame, or None when there is none.
    pub fn track(&mut self, frame: &Frame) -> Result<Option<TrackedFace>> {
        let format = self.options.format;
        if let Some(roi) = self.roi {
            let result = self.mesh.run(frame, &format, &roi)?;
            if result.face_flag >= self.options.min_face_flag {
                return Ok(Some(self.accept(result, None)));
            }
            // Lost while tracking: the face may have moved out of the ROI; detect afresh.
            self.roi = None;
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

//! What `decode` reports: the `--stats` JSON and the summary line.

use facecodec_decoder::DecodeSummary;
use facecodec_live::latency::LatencySummary;
use facecodec_quality::QualitySummary;
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct DecodeStats {
    pub frames: u64,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub stream_bytes: u64,
    pub concealed_frames: u64,
    pub repeated_frames: u64,
    pub dropped_frames: u64,
    pub damage_reports: u64,
    pub truncated: bool,
    /// Frames the stream asked to draw past the plausible states (SPEC §5.5), drawn
    /// clamped into them.
    pub implausible_frames: u64,
    /// Recalibrations applied, and reference textures taken at a frame's state (codec 2).
    pub recalibrations: u64,
    pub new_references: u64,
    /// Texture patches bound (codec 3) and switches between the references (SPEC §4.8).
    pub patches: u64,
    pub reference_switches: u64,
    /// Refinements of a whole texture's face added (codec 4, SPEC §4.2.2).
    pub refinements: u64,
    /// Mouth-interior colours applied (MouthInterior packets, SPEC §4.9).
    pub mouth_interiors: u64,
    /// Times the decoder went out of step (a patch whose frame was concealed or never
    /// shown): it drew from the last whole texture until the encoder restarted (SPEC §4.8).
    pub out_of_step: u64,
    /// Frames shown while the encoder said it had lost the face (the last good face
    /// held, or the mesh's fit).
    pub face_lost_frames: u64,
    pub decode_fps: f64,
    /// FNV-1a of the decoded parameter vectors (f32 LE), hex.
    pub parameter_checksum: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame_psnr_db: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub face_psnr_db: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quality: Option<QualitySummary>,
    /// From the bytes of a frame arriving to the frame shown (--view) or written out.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_packet_to_shown: Option<LatencySummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_packet_to_output: Option<LatencySummary>,
    /// Frames put on screen (--view), and why the decode ended early, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shown_frames: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped_by: Option<String>,
    pub wall_seconds: f64,
    pub cpu_seconds: f64,
    /// `--listen`: the call.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub call: Option<CallStats>,
}

#[derive(Debug, Serialize, Default)]
pub struct CallStats {
    pub from: String,
    pub sender: String,
    /// The receiver joined a call under way (output starts at its first Refresh).
    pub joined: bool,
    /// The first frame index output.
    pub first_frame: Option<u64>,
    /// Seconds from the connection to the first frame shown (--view) or written.
    pub connect_to_first_frame_s: Option<f64>,
    pub lost_datagrams: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub summary: Option<facecodec_transport::CallSummary>,
}

pub fn summary_line(s: &DecodeStats, summary: &DecodeSummary) -> String {
    let mut line = format!(
        "{} frames {}x{} at {:.2} fps, {:.0} fps decoded",
        s.frames, s.width, s.height, s.fps, s.decode_fps
    );
    if let Some(q) = &s.quality {
        match q.face_psnr_db {
            Some(face) => line += &format!(", face {face:.2} dB"),
            None => line += ", no face found on the reference",
        }
        line += &format!(", frame {:.2} dB", q.frame_psnr_db);
    }
    if summary.face_lost_frames > 0 {
        line += &format!(
            "; {} frames with the face lost by the encoder (held)",
            summary.face_lost_frames
        );
    }
    if summary.implausible_frames > 0 {
        line += &format!(
            "; {} frames asked for an implausible face, drawn clamped",
            summary.implausible_frames
        );
    }
    if summary.damaged() {
        line += &format!(
            "; damaged: {} frames concealed, {} repeated, {} dropped, {} damage reports{}",
            summary.concealed_frames,
            summary.repeated_frames,
            summary.dropped_frames,
            summary.damage_reports,
            if summary.truncated { ", truncated" } else { "" }
        );
    }
    line
}

//! What an encode did, for `--stats` and sweeps.

use serde::{Deserialize, Serialize};

/// The encoder's figures. Keys are stable: new ones are added, none renamed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncodeStats {
    pub frames: u64,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub seconds: f64,
    pub target_bitrate_bps: f64,
    /// Signature + Header packet.
    pub header_bytes: u64,
    /// The start-up texture: its ReferenceTexture packet and its face's refinement
    /// (SPEC §4.2.2), framing included.
    pub texture_bytes: u64,
    pub texture_quality: u8,
    /// Of `texture_bytes`, the refinement's packet (0: none).
    #[serde(default)]
    pub texture_refinement_bytes: u64,
    /// Every ReferenceTexture packet sent with a recalibration (framing included),
    /// recovery textures among them.
    #[serde(default)]
    pub recalibration_texture_bytes: u64,
    /// Parameter-stream packets: Parameters, Refresh, End and Recalibration (framing
    /// included).
    pub parameter_bits: u64,
    pub parameter_bitrate_bps: f64,
    /// Every byte of the stream (as a file: signature included).
    pub total_bytes: u64,
    /// `total_bytes` over the sequence's duration.
    pub total_bitrate_bps: f64,
    /// Every byte after the start-up texture over the duration: what `--bitrate` governs.
    #[serde(default)]
    pub after_texture_bitrate_bps: f64,
    pub coded_frames: u64,
    pub skipped_frames: u64,
    pub refresh_frames: u64,
    pub mean_q: f64,
    /// Largest 2-s window of parameter bits, and the cap it must stay under.
    pub max_window_bits: u64,
    pub window_limit_bits: f64,
    pub window_violations: u64,
    /// Largest 10-s window of every byte after the start-up texture (recovery textures
    /// apart), in bits, its cap (1.1 × target × 10 s) and the windows over it
    /// (SPEC §6.1).
    #[serde(default)]
    pub max_window_10s_bits: u64,
    #[serde(default)]
    pub window_10s_limit_bits: f64,
    #[serde(default)]
    pub window_10s_violations: u64,
    /// New reference textures sent after the face was lost for over 1 s (at most one
    /// per 10 s): counted apart from the 10-s windows (SPEC §6.1).
    #[serde(default)]
    pub recovery_texture_bytes: u64,
    /// Texture updates: patches (SPEC §4.2 codec 3) and UseReference packets (§4.8),
    /// framing included; and how many patches. Inside the 10-s windows, at most the
    /// texture share of the target.
    #[serde(default)]
    pub patch_bytes: u64,
    #[serde(default)]
    pub patches: u64,
    /// UseReference packets: the decoder told to draw from the other reference.
    #[serde(default)]
    pub reference_switches: u64,
    /// Of them, restarts (SPEC §4.8): both ends back on reference 0 after a receiver
    /// joined or lost its way.
    #[serde(default)]
    pub reference_restarts: u64,
    /// MouthInterior packets (SPEC §4.9): the colour of an open mouth's interior, sent
    /// when the frames show it has moved; parameter packets (the 2-s windows).
    #[serde(default)]
    pub mouth_interiors: u64,
    /// Frames where analysis reported tracking loss.
    pub tracking_loss_frames: u64,
    /// Re-fits after a loss (with a Recalibration packet and a texture, or, keeping the
    /// texture, with nothing sent).
    pub recalibrations: u64,
    /// Frames lost by analysis that show the face mesh's fit of the frame instead of the
    /// last good face (a face seen but turned or half out of the frame).
    #[serde(default)]
    pub mesh_shown_frames: u64,
    /// Frame slots where the encoder ran the face mesh (calibration, re-fits).
    #[serde(default)]
    pub mesh_frames: u64,
    /// Recalibrations that sent a new reference texture.
    #[serde(default)]
    pub recalibration_textures: u64,
    /// Input frames before the first face (sent as copies of the first frame with one).
    #[serde(default)]
    pub frames_before_face: u64,
    /// Frame slots with no input frame (a live source's late frames): sent as skipped.
    #[serde(default)]
    pub missing_frames: u64,
    pub mean_residual: f64,
    /// Largest packet, bytes (framing included), and the maximum packet size: packets
    /// that may travel as datagrams are never larger.
    #[serde(default)]
    pub largest_packet_bytes: u64,
    #[serde(default)]
    pub max_packet_bytes: u64,
    /// Frames per second of reading + analysis + coding (set by the caller that timed it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub encode_fps: Option<f64>,
}

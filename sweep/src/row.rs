//! One point's figures: a row of `sweep.csv`. Columns are added, never renamed, so
//! that CSVs of different runs and shards concatenate (the header row of each is the
//! same).

use serde::{Deserialize, Serialize};

/// Which codec a point went through.
pub const FACECODEC: &str = "facecodec";
pub const AV1: &str = "libaom-av1";
pub const X264: &str = "libx264";

/// One point (sequence × codec × setting), or one failed sequence (its error, the
/// codec and setting empty).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub sequence: String,
    /// facecodec, libaom-av1, libx264; empty for a sequence that failed as a whole.
    pub codec: String,
    /// What was asked of the codec: "1000 bit/s", "crf 63", "4 kbit/s 2-pass".
    pub setting: String,
    pub frames: Option<u64>,
    /// WxH.
    pub size: String,
    /// facecodec's --bitrate, or x264's two-pass target; none for AV1's constant quality.
    pub target_bps: Option<f64>,
    /// facecodec's parameter packets (SPEC §6) over the clip.
    pub parameter_bps: Option<f64>,
    /// Every byte of the stream over the clip's duration.
    pub all_in_bps: Option<f64>,
    /// Every byte after the start-up texture (facecodec) or after the first frame's
    /// packet (the others' keyframe), over the clip's duration.
    pub after_startup_bps: Option<f64>,
    /// facecodec's start-up texture packet; the others' first (key)frame packet.
    pub startup_bytes: Option<u64>,
    /// Mean over the frames with a face of the per-frame face Y-PSNR.
    pub face_psnr_db: Option<f64>,
    /// All face pixels of all those frames pooled into one MSE.
    pub face_psnr_pooled_db: Option<f64>,
    pub frame_psnr_db: Option<f64>,
    pub face_frames: Option<u64>,
    pub frames_below_15_db: Option<u64>,
    /// Frames per second of encoding (facecodec: analysis and coding in-process; the
    /// others: the ffmpeg process, both passes for x264), and of decoding.
    pub encode_fps: Option<f64>,
    pub decode_fps: Option<f64>,
    /// facecodec: 2-s and 10-s windows over the rate rule's limits (SPEC §6.1).
    pub windows_over: Option<u64>,
    /// facecodec: per frame, the mean distance of the decoded (quantised) state's mapped
    /// Candide vertices from the mesh landmarks found on the original frame, in % of the
    /// inter-ocular distance (the calibration figure, on every frame with a face): its
    /// median, 95th percentile (nearest rank) and largest, and the frame of the largest.
    pub tracking_error_median_pct: Option<f64>,
    pub tracking_error_p95_pct: Option<f64>,
    pub tracking_error_max_pct: Option<f64>,
    pub tracking_error_worst_frame: Option<u64>,
    /// The same figures over only the frames on which the encoder did not run the face
    /// mesh (no calibration or re-fit there): the tracker on its own.
    pub tracking_error_tracker_only_median_pct: Option<f64>,
    pub tracking_error_tracker_only_p95_pct: Option<f64>,
    pub tracking_error_tracker_only_max_pct: Option<f64>,
    /// Frames on which the encoder ran the face mesh.
    pub mesh_frames: Option<u64>,
    /// Why there are no figures; empty when there are.
    pub error: String,
}

impl Row {
    /// A failed point or sequence.
    pub fn failed(sequence: &str, codec: &str, setting: &str, error: impl ToString) -> Row {
        Row {
            sequence: sequence.into(),
            codec: codec.into(),
            setting: setting.into(),
            error: error.to_string(),
            ..Row::default()
        }
    }

    pub fn is_ok(&self) -> bool {
        self.error.is_empty()
    }
}

/// Reads the rows of a `sweep.csv` (a shard's), whose header must be this version's.
pub fn read_csv(path: &std::path::Path) -> Result<Vec<Row>, crate::SweepError> {
    let mut reader = csv::Reader::from_path(path)?;
    let found: Vec<String> = reader.headers()?.iter().map(String::from).collect();
    if found != header() {
        return Err(crate::SweepError::Header {
            found: found.join(","),
            expected: header().join(","),
        });
    }
    let mut rows = Vec::new();
    for r in reader.deserialize() {
        rows.push(r?);
    }
    Ok(rows)
}

/// A CSV writer that flushes every row: an interrupted sweep keeps what it finished.
pub struct CsvOut {
    writer: csv::Writer<std::fs::File>,
}

impl CsvOut {
    /// Creates (truncates) `path` and writes the header row.
    pub fn create(path: &std::path::Path) -> Result<CsvOut, crate::SweepError> {
        let mut writer = csv::WriterBuilder::new()
            .has_headers(false)
            .from_path(path)?;
        writer.write_record(header())?;
        writer.flush()?;
        Ok(CsvOut { writer })
    }

    pub fn write(&mut self, row: &Row) -> Result<(), crate::SweepError> {
        self.writer.serialize(row)?;
        self.writer.flush()?;
        Ok(())
    }
}

/// The header row: the field names of [`Row`], in order.
pub fn header() -> Vec<&'static str> {
    vec![
        "sequence",
        "codec",
        "setting",
        "frames",
        "size",
        "target_bps",
        "parameter_bps",
        "all_in_bps",
        "after_startup_bps",
        "startup_bytes",
        "face_psnr_db",
        "face_psnr_pooled_db",
        "frame_psnr_db",
        "face_frames",
        "frames_below_15_db",
        "encode_fps",
        "decode_fps",
        "windows_over",
        "tracking_error_median_pct",
        "tracking_error_p95_pct",
        "tracking_error_max_pct",
        "tracking_error_worst_frame",
        "tracking_error_tracker_only_median_pct",
        "tracking_error_tracker_only_p95_pct",
        "tracking_error_tracker_only_max_pct",
        "mesh_frames",
        "error",
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_names_the_fields_in_order_and_rows_read_back() {
        let dir = std::env::temp_dir().join(format!("facecodec-sweep-row-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sweep.csv");
        let mut out = CsvOut::create(&path).unwrap();
        let ok = Row {
            sequence: "a".into(),
            codec: FACECODEC.into(),
            setting: "300 bit/s".into(),
            frames: Some(30),
            size: "176x144".into(),
            face_psnr_db: Some(25.123456789),
            ..Row::default()
        };
        let bad = Row::failed(
            "b, with a comma",
            "",
            "",
            "cannot open b: \"no\"\nsecond line",
        );
        out.write(&ok).unwrap();
        out.write(&bad).unwrap();
        drop(out);
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next().unwrap(), header().join(","));
        // serde's own field order is the header's.
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&ok).unwrap();
        let serde_header = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(serde_header.lines().next().unwrap(), header().join(","));
        assert!(text.ends_with('\n'));
        assert_eq!(read_csv(&path).unwrap(), vec![ok, bad]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

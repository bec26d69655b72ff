//! `sweep`'s options.

use clap::Parser;
use std::path::PathBuf;

/// Rate against face PSNR over many sequences, through the facecodec library in-process,
/// and beside libaom-av1 and libx264 (--compare-ffmpeg).
///
/// Each sequence is read once and its face found on every frame (the face oval of the
/// 468-point mesh: the face PSNR's region, the same for every codec); each point encodes
/// and decodes it and is measured on those masks. Points run in parallel over the
/// cores. Writes DIR/sweep.csv (one row per point, flushed as each finishes: Ctrl-C
/// keeps the finished rows), DIR/sweep.png (face PSNR against the all-in bit rate) and
/// DIR/sweep.after-startup.png (against the rate after the start-up texture).
///
/// Examples:
///   sweep ../shared/data/sequences --out sweep
///   sweep talk.y4m call.y4m --rates 300,1000 --compare-ffmpeg --sheets --per-frame
///   sweep corpus/ --shard 3/16 --out shards/3     (one shard of a large corpus)
///   sweep --merge shards/*/sweep.csv --out all    (their rows in one CSV and plot)
#[derive(Debug, Parser)]
#[command(name = "sweep", version, verbatim_doc_comment)]
pub struct Args {
    /// Sequences (.y4m, or raw 4:2:0 .yuv with WxH in the name) or folders of them;
    /// with --merge, the sweep.csv files to merge.
    #[arg(value_name = "SEQUENCE", required = true)]
    pub inputs: Vec<PathBuf>,
    /// facecodec target bit rates (bit/s), comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "300,600,1000,2000"
    )]
    pub rates: Vec<f64>,
    /// Share of each rate for texture patches, 0..=0.9 (as `encode --texture-share`;
    /// default: the encoder's). 0 measures the tracking alone: the patch schedule makes
    /// each point's face PSNR swing by a few tenths of a dB for any small change.
    #[arg(long, value_name = "SHARE")]
    pub texture_share: Option<f64>,
    /// Output folder (created if missing).
    #[arg(long, short, value_name = "DIR", default_value = "sweep")]
    pub out: PathBuf,
    /// Points run at once (default: one per core).
    #[arg(long, short, value_name = "N")]
    pub jobs: Option<usize>,
    /// Also encode with ffmpeg's libaom-av1 (constant quality, one keyframe) and libx264
    /// (two-pass at its lowest accepted rates), decode back and measure the same way.
    /// Without ffmpeg (or one of the encoders) a one-line notice, and the rest runs.
    #[arg(long)]
    pub compare_ffmpeg: bool,
    /// libaom-av1 `-crf` values (63 is its coarsest: its lowest rates).
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "63,58,53,48"
    )]
    pub av1_crf: Vec<u32>,
    /// libx264 two-pass rates in kbit/s (default: the lowest x264 accepts for the
    /// sequence, which a first pass over it finds, and 2 and 4 times it).
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub x264_kbps: Option<Vec<u32>>,
    /// A contact sheet per sequence (DIR/SEQ.sheet.png): the original and every point's
    /// decoded frames, five frames across the clip.
    #[arg(long)]
    pub sheets: bool,
    /// The face PSNR of every frame per sequence: DIR/SEQ.frames.png and .csv.
    #[arg(long)]
    pub per_frame: bool,
    /// Runs only shard K of N (1-based): the sequences whose place i in the list (from
    /// 0; folders sorted by name) has i mod N = K-1. Shards' CSVs merge with --merge.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// The inputs are sweep.csv files (shards): writes their rows to DIR/sweep.csv and
    /// the plots of all of them.
    #[arg(long, conflicts_with_all = ["rates", "texture_share", "jobs", "compare_ffmpeg", "av1_crf", "x264_kbps", "sheets", "per_frame", "shard", "model"])]
    pub merge: bool,
    /// The Candide model file (.wfm) instead of the embedded Candide-3.1.6.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// No progress bar and no line per point (errors and notices still).
    #[arg(short, long)]
    pub quiet: bool,
}

fn parse_shard(text: &str) -> Result<(usize, usize), String> {
    let bad = || format!("{text}: expected K/N with 1 <= K <= N, e.g. 3/16");
    let (k, n) = text.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || n == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_shard("3/16"), Ok((3, 16)));
        assert_eq!(parse_shard("1/1"), Ok((1, 1)));
        for bad in ["0/4", "5/4", "4", "a/b", "1/0", ""] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }
}

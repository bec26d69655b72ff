//! # facecodec-cli: the edges the programs share
//!
//! `encode`, `decode` and the tools write files, read model files and talk to a
//! terminal the same way; that code lives here once.

use std::fs::File;

/// The options `encode` and `decode` share (flattened into each one's arguments).
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// The Candide model file (.wfm) instead of the embedded Candide-3.1.6: encoder and
    /// decoder need the same one.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Writes the figures as JSON to FILE (/dev/stderr works: a log it is redirected to
    /// is not truncated).
    #[arg(long, value_name = "FILE")]
    pub stats: Option<PathBuf>,
    /// Writes the parameters of every frame as CSV: frame, 3 rotations (rad), 3
    /// translations (pel), the AUs; `encode` the values sent (before quantisation),
    /// `decode` the values shown, in the same columns.
    #[arg(long, value_name = "FILE.csv")]
    pub parameters: Option<PathBuf>,
    /// No summary on stderr (errors, warnings and damage reports still).
    #[arg(short, long)]
    pub quiet: bool,
}
use std::io::{self, IsTerminal, Write};
use std::path::{Path, PathBuf};

/// The Candide model: a `.wfm` file, or the embedded Candide-3.1.6.
pub fn load_model(path: Option<&Path>) -> Result<candide::Model, String> {
    let Some(p) = path else {
        return Ok(candide::Model::candide3());
    };
    let bytes = std::fs::read(p).map_err(|e| format!("cannot read model {}: {e}", p.display()))?;
    candide::Model::from_wfm(&bytes).map_err(|e| format!("model {}: {e}", p.display()))
}

/// Writes `value` as pretty JSON and a newline. `/dev/stderr` and `/dev/stdout` go
/// through the process's own handles (reopening them would truncate a file they are
/// redirected to, and two programs of a pipe would overwrite each other's lines).
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), String> {
    let mut text =
        serde_json::to_string_pretty(value).map_err(|e| format!("cannot write JSON: {e}"))?;
    text.push('\n');
    let result = match path.to_str() {
        Some("/dev/stderr" | "/dev/fd/2" | "/proc/self/fd/2") => {
            io::stderr().lock().write_all(text.as_bytes())
        }
        Some("/dev/stdout" | "/dev/fd/1" | "/proc/self/fd/1") => {
            let mut out = io::stdout().lock();
            out.write_all(text.as_bytes()).and_then(|_| out.flush())
        }
        _ => std::fs::write(path, text),
    };
    result.map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Why a program stops: a sentence for stderr and an exit status (1: an input or an
/// output failed, 2: bad options).
#[derive(Debug)]
pub struct Failure {
    pub code: i32,
    pub message: String,
}

impl<E: std::fmt::Display> From<E> for Failure {
    fn from(e: E) -> Failure {
        Failure {
            code: 1,
            message: e.to_string(),
        }
    }
}

/// A bad option: exit status 2.
pub fn usage(e: impl std::fmt::Display) -> Failure {
    Failure {
        code: 2,
        message: e.to_string(),
    }
}

/// Runs a program's body and exits: status 0, or the failure's status with its
/// sentence on stderr, prefixed with the program's name. `Ok(false)`: exit 1 without a
/// message (the body already reported, e.g. a damaged input decoded as far as it went).
pub fn exit_with(program: &str, result: Result<bool, Failure>) -> ! {
    let code = match result {
        Ok(clean) => i32::from(!clean),
        Err(f) => {
            eprintln!("{program}: {}", f.message);
            f.code
        }
    };
    std::process::exit(code)
}

/// When a program that reads its input from stdin is started in a terminal with
/// nothing piped in, it would wait silently: say what it waits for.
pub fn hint_if_stdin_is_a_terminal(program: &str, what: &str) {
    if io::stdin().is_terminal() {
        eprintln!(
            "{program}: reading {what} from the terminal; pipe it in or name a file \
             ({program} --help), Ctrl-D ends"
        );
    }
}

/// Where a program writes its main output: a file, created only when the first byte
/// is written (an early error leaves no empty file behind), or stdout (`-` or none).
pub struct Output {
    target: Target,
    path: Option<PathBuf>,
}

enum Target {
    Pending,
    File(io::BufWriter<File>),
    Stdout(io::Stdout),
}

impl Output {
    /// `path`: None or `-` for stdout. `binary`: the output is not text (a stream): a
    /// terminal is refused here, before any work.
    pub fn new(path: Option<&Path>, binary: bool, what: &str) -> Result<Output, String> {
        let path = path.filter(|p| p.as_os_str() != "-").map(Path::to_path_buf);
        if path.is_none() && binary && io::stdout().is_terminal() {
            return Err(format!(
                "the {what} would go to the terminal: give -o FILE or redirect stdout"
            ));
        }
        Ok(Output {
            target: if path.is_some() {
                Target::Pending
            } else {
                Target::Stdout(io::stdout())
            },
            path,
        })
    }

    fn open(&mut self) -> io::Result<&mut dyn Write> {
        if let (Target::Pending, Some(p)) = (&self.target, &self.path) {
            let file = File::create(p).map_err(|e| {
                io::Error::new(e.kind(), format!("cannot create {}: {e}", p.display()))
            })?;
            self.target = Target::File(io::BufWriter::new(file));
        }
        Ok(match &mut self.target {
            Target::File(f) => f,
            Target::Stdout(s) => s,
            Target::Pending => return Err(io::Error::other("no output")),
        })
    }
}

impl Write for Output {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.open()?.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        match &mut self.target {
            Target::Pending => Ok(()),
            Target::File(f) => f.flush(),
            Target::Stdout(s) => s.flush(),
        }
    }
}

/// The network identity options `encode` and `decode` share.
#[derive(Debug, Clone, clap::Args)]
pub struct IdentityArgs {
    /// This side's identity for calls: a private key and self-signed certificate (PEM),
    /// made on first use with mode 0600 and never overwritten (default:
    /// $XDG_CONFIG_HOME/facecodec/identity.pem, or ~/.config/facecodec/identity.pem).
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
    /// Prints this side's fingerprint (sha256:…, what the other side passes to --peer or
    /// --allow), making the --key file if it is missing, and exits.
    #[arg(long)]
    pub fingerprint: bool,
}

impl IdentityArgs {
    /// The key file: --key, or the default under the user's configuration directory
    /// (made, mode 0700, when missing).
    pub fn key_path(&self) -> Result<PathBuf, Failure> {
        if let Some(p) = &self.key {
            return Ok(p.clone());
        }
        let base = std::env::var_os("XDG_CONFIG_HOME")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))
            .ok_or("no --key given and neither XDG_CONFIG_HOME nor HOME is set")?;
        let dir = base.join("facecodec");
        if !dir.exists() {
            use std::os::unix::fs::DirBuilderExt;
            std::fs::DirBuilder::new()
                .recursive(true)
                .mode(0o700)
                .create(&dir)
                .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        }
        Ok(dir.join("identity.pem"))
    }

    /// The identity, made on first use (said on stderr).
    pub fn load(&self, program: &str) -> Result<facecodec_transport::Identity, Failure> {
        let path = self.key_path()?;
        let (identity, created) = facecodec_transport::Identity::load_or_create(&path)?;
        if created {
            eprintln!(
                "{program}: made a new identity in {} ({})",
                path.display(),
                identity.fingerprint()
            );
        }
        Ok(identity)
    }

    /// `--fingerprint`: the fingerprint on stdout.
    pub fn print_fingerprint(&self, program: &str) -> Result<(), Failure> {
        let identity = self.load(program)?;
        println!("{}", identity.fingerprint());
        Ok(())
    }
}

/// The video format a stream header describes (what a decoder's sinks and window are
/// opened with).
pub fn video_format(h: &facecodec_protocol::Header) -> facecodec_video::VideoFormat {
    facecodec_video::VideoFormat {
        width: h.width as usize,
        height: h.height as usize,
        fps: h.fps,
        pixel_aspect: h.pixel_aspect,
        siting: h.chroma_siting,
    }
}

/// Parses a fingerprint option (`--peer`, `--allow`).
pub fn fingerprint(text: &str) -> Result<facecodec_transport::Fingerprint, String> {
    text.parse()
        .map_err(|e: facecodec_transport::TransportError| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_appear_only_when_written() {
        let dir = std::env::temp_dir().join(format!("facecodec-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("out.bin");
        let _ = std::fs::remove_file(&p);
        let mut o = Output::new(Some(&p), true, "stream").unwrap();
        assert!(!p.exists());
        o.write_all(b"abc").unwrap();
        o.flush().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"abc");
        let j = dir.join("s.json");
        write_json(&j, &serde_json::json!({"a": 1})).unwrap();
        assert!(std::fs::read_to_string(&j).unwrap().ends_with("}\n"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! The output edge of `encode`: a thread that writes the stream (signature, then
//! packets as they complete, each flushed: live pipes) or hands the packets to a QUIC
//! call (`--send`), measures each frame's latency from capture to the packet leaving,
//! and writes `--timing`.

use facecodec_cli::{Failure, Output};
use facecodec_encoder::EncodedPacket;
use facecodec_live::latency::{LatencyMeter, LatencySummary};
use facecodec_live::monotonic_now;
use facecodec_protocol::Packet;
use facecodec_transport::{CallSender, SendReport};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::thread::JoinHandle;
use std::time::Duration;

/// One packet to write, with the capture times of the frames it completes.
pub struct Sent {
    data: Vec<u8>,
    reliable: bool,
    frames: Vec<(u64, Duration)>,
}

impl Sent {
    /// The packet and the frames it carries (taken out of `captured_at`).
    pub fn of(packet: EncodedPacket, captured_at: &mut BTreeMap<u64, Duration>) -> Sent {
        let frames = match &packet.packet {
            Packet::Parameters(p) => {
                let end = p.first_frame.saturating_add(p.frame_count as u64);
                let later = captured_at.split_off(&end);
                let carried = std::mem::replace(captured_at, later);
                carried
                    .into_iter()
                    .filter(|(slot, _)| *slot >= p.first_frame)
                    .collect()
            }
            _ => Vec::new(),
        };
        Sent {
            data: packet.data,
            reliable: packet.reliable,
            frames,
        }
    }
}

/// Where the stream goes.
pub enum Destination {
    /// A file or stdout.
    Stream(Output),
    /// A receiver over QUIC.
    Call(CallSender),
}

type Written = (LatencyMeter, Option<SendReport>);

pub struct OutputThread {
    sender: crossbeam_channel::Sender<Sent>,
    thread: JoinHandle<Result<Written, Failure>>,
}

impl OutputThread {
    pub fn start(destination: Destination, timing: Option<&Path>) -> Result<OutputThread, Failure> {
        let mut timing = match timing {
            Some(p) => Some(Output::new(Some(p), false, "timing").map_err(facecodec_cli::usage)?),
            None => None,
        };
        // Unbounded: packets are a few per second and small; the stream must not be cut.
        let (sender, receiver) = crossbeam_channel::unbounded::<Sent>();
        let thread = std::thread::Builder::new()
            .name("output".into())
            .spawn(move || -> Result<Written, Failure> {
                let mut latency = LatencyMeter::default();
                let mut first = true;
                let (mut out, call) = match destination {
                    Destination::Stream(o) => (Some(o), None),
                    Destination::Call(c) => (None, Some(c)),
                };
                for sent in receiver {
                    if first {
                        if let Some(o) = out.as_mut() {
                            o.write_all(&facecodec_protocol::signature())?;
                        }
                        if let Some(t) = timing.as_mut() {
                            t.write_all(b"frame,captured_ns,sent_ns\n")?;
                        }
                        first = false;
                    }
                    if let Some(o) = out.as_mut() {
                        o.write_all(&sent.data)?;
                        o.flush()?;
                    }
                    if let Some(c) = &call {
                        if !c.send(sent.data, sent.reliable) {
                            // The call stopped (refused, unreachable): finish() says why.
                            break;
                        }
                    }
                    let now = monotonic_now();
                    for (slot, captured) in sent.frames {
                        latency.record(now.saturating_sub(captured));
                        if let Some(t) = timing.as_mut() {
                            writeln!(t, "{slot},{},{}", captured.as_nanos(), now.as_nanos())?;
                        }
                    }
                }
                if let Some(o) = out.as_mut() {
                    o.flush()?;
                }
                if let Some(t) = timing.as_mut() {
                    t.flush()?;
                }
                let report = call.map(CallSender::finish).transpose()?;
                Ok((latency, report))
            })
            .map_err(|e| format!("cannot start the output thread: {e}"))?;
        Ok(OutputThread { sender, thread })
    }

    /// Queues a packet; false when the output thread has stopped on a write error
    /// (finish() says which).
    pub fn send(&self, sent: Sent) -> bool {
        self.sender.send(sent).is_ok()
    }

    /// Waits for everything to be written (a call: sent and confirmed): the latency
    /// figures and the call's report, or the write error.
    pub fn finish(self) -> Result<(Option<LatencySummary>, Option<SendReport>), Failure> {
        drop(self.sender);
        let (meter, report) = self
            .thread
            .join()
            .unwrap_or_else(|_| Err(Failure::from("the output thread panicked")))?;
        Ok((meter.summary(), report))
    }
}

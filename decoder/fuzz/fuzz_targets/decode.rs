//! Fuzzes the whole decoder library: arbitrary bytes in, rendered frames out, the
//! renderer included. The first byte picks the mode (a byte stream fed in chunks whose
//! sizes the input picks, or datagrams: length-prefixed whole packets) and the rest is
//! the input. Nothing may panic; every frame has the header's size, indices come in
//! order, and memory and time stay bounded by the decoder's limits (frames up to CIF,
//! at most 64 repeated frames per gap, at most 48 frames pulled per input).
//!
//! `cd decoder/fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run decode`

#![no_main]

use candide::Model;
use facecodec_decoder::{Decoder, DecoderConfig, InputKind, Output};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn model() -> &'static Model {
    static MODEL: OnceLock<Model> = OnceLock::new();
    MODEL.get_or_init(Model::candide3)
}

/// Frames pulled per input: enough to reach every state, few enough for speed.
const MAX_FRAMES: usize = 48;

struct Check {
    frames: usize,
    next_index: u64,
    size: Option<(usize, usize)>,
}

impl Check {
    /// Drains the decoder; false once enough frames were seen.
    fn drain(&mut self, decoder: &mut Decoder) -> bool {
        loop {
            match decoder.receive() {
                Ok(Some(Output::Header(h))) => {
                    self.size = Some((h.width as usize, h.height as usize));
                    self.next_index = 0;
                }
                Ok(Some(Output::Frame(f))) => {
                    assert_eq!(Some((f.frame.width(), f.frame.height())), self.size);
                    assert!(f.index >= self.next_index, "indices in order");
                    self.next_index = f.index + 1;
                    self.frames += 1;
                    if self.frames >= MAX_FRAMES {
                        return false;
                    }
                }
                Ok(Some(Output::Notice(n))) => {
                    let _ = n.to_string();
                }
                Ok(None) => return true,
                Err(e) => {
                    let _ = e.to_string();
                    return false;
                }
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let config = DecoderConfig {
        max_pixels: 352 * 288,
        max_fill: 64,
        ..DecoderConfig::default()
    };
    let packets = mode & 1 == 1;
    let kind = if packets {
        InputKind::Packets
    } else {
        InputKind::Stream
    };
    let mut decoder = Decoder::with_config(model().clone(), config, kind);
    let mut check = Check {
        frames: 0,
        next_index: 0,
        size: None,
    };
    let mut at = 0;
    while at < rest.len() {
        let len = if packets {
            // Each datagram: a 2-byte length (LE), then that many bytes.
            let lo = rest[at] as usize;
            let hi = rest.get(at + 1).copied().unwrap_or(0) as usize;
            at = (at + 2).min(rest.len());
            lo | hi << 8
        } else {
            1 + (mode as usize >> 1) * 37
        };
        let end = (at + len).min(rest.len());
        if packets {
            decoder.send_packet(&rest[at..end]);
        } else {
            decoder.send_bytes(&rest[at..end]);
        }
        at = end;
        if !check.drain(&mut decoder) {
            return;
        }
    }
    decoder.end_of_input();
    if check.drain(&mut decoder) {
        let _ = decoder.outcome();
    }
});

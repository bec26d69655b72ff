//! Fuzzes the resynchronising stream reader and everything behind it: arbitrary bytes,
//! fed in chunks whose sizes the input picks, through `StreamReader`, then every packet
//! into a `ParameterDecoder` (Parameters, Refresh, Recalibration, End; a Header packet
//! starts a new decoder if it matches the model) and texture packets into
//! `decode_texture` at the header's size (when small). Nothing may panic.
//!
//! `cd protocol/fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run stream_reader`

#![no_main]

use candide::{Auv, Model};
use facecodec_protocol::{
    decode_packet, decode_texture, DecoderEvent, Header, Packet, ParameterDecoder, StreamReader,
};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn model() -> &'static Model {
    static MODEL: OnceLock<Model> = OnceLock::new();
    MODEL.get_or_init(Model::candide3)
}

fuzz_target!(|data: &[u8]| {
    let model = model();
    let Some((&chunking, rest)) = data.split_first() else {
        return;
    };
    let mut header = Header::new(model, 64, 48, (30, 1), &Auv::TRACKED);
    let Ok(mut decoder) = ParameterDecoder::new(&header, model) else {
        return;
    };
    let mut reader = if chunking & 0x80 != 0 {
        StreamReader::without_signature()
    } else {
        StreamReader::new()
    };
    let chunk = 1 + (chunking & 0x3f) as usize;
    let handle = |p: Packet, decoder: &mut ParameterDecoder, header: &mut Header| {
        match &p {
            Packet::Header(h) => {
                if let Ok(d) = ParameterDecoder::new(h, model) {
                    *decoder = d;
                    *header = (**h).clone();
                }
            }
            Packet::ReferenceTexture(t) => {
                if (header.width as u64) * (header.height as u64) <= 352 * 288 {
                    let _ = decode_texture(&t.data, header.width as usize, header.height as usize);
                }
            }
            _ => {}
        }
        for e in decoder.push_packet(&p) {
            if let DecoderEvent::Frame { values, .. } = e {
                assert!(values.iter().all(|v| v.is_finite()));
            }
        }
        // Re-encoding a parsed packet gives bytes that parse back to the same packet.
        if let Ok(bytes) = p.to_bytes() {
            assert_eq!(decode_packet(&bytes).ok(), Some(p));
        }
    };
    for c in rest.chunks(chunk) {
        reader.feed(c);
        loop {
            match reader.poll() {
                Ok(Some(p)) => handle(p, &mut decoder, &mut header),
                Ok(None) => break,
                Err(_) => continue,
            }
        }
    }
    reader.finish();
    loop {
        match reader.poll() {
            Ok(Some(p)) => handle(p, &mut decoder, &mut header),
            Ok(None) => break,
            Err(_) => continue,
        }
    }
    let _ = decoder.finish();
    let _ = decode_packet(rest);
});

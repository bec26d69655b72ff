//! What a call asks of the encoder (`encode --send`, `call`): a Refresh after a loss,
//! the datagram limit, a rate that follows the path.

use facecodec_encoder::Encoder;
use facecodec_transport::SenderEvent;

/// The lowest target a call's path may push the rate to (the design range's floor).
pub const CALL_MIN_BITRATE_BPS: f64 = 300.0;

/// What the call asks of the encoder (a Refresh after a loss, a packet size, a rate);
/// false once the call has stopped for good.
pub fn follow_the_call(
    encoder: &mut Encoder,
    events: &crossbeam_channel::Receiver<SenderEvent>,
    program: &str,
    quiet: bool,
) -> bool {
    while let Ok(event) = events.try_recv() {
        match event {
            SenderEvent::RefreshWanted { join: true, .. } => encoder.request_refresh(),
            SenderEvent::RefreshWanted { .. } => encoder.request_refresh_after_loss(),
            SenderEvent::MaxPacketBytes(n) => {
                // Never above the file stream's: a call sends what a file would.
                encoder.set_max_packet_bytes(n.min(facecodec_encoder::DEFAULT_MAX_PACKET_BYTES))
            }
            SenderEvent::Bitrate(b) => {
                encoder.set_bitrate(b);
                if !quiet {
                    eprintln!("{program}: the path's round trip changed: target now {b:.0} bit/s");
                }
            }
            SenderEvent::Connected { addr, peer, join } if !quiet => {
                let joins = if join {
                    ", which joins the call under way"
                } else {
                    ""
                };
                eprintln!("{program}: connected to {addr} (peer {peer}){joins}");
            }
            SenderEvent::Disconnected { why } => {
                eprintln!("{program}: the connection dropped ({why}); reconnecting");
            }
            SenderEvent::Stopped { .. } => return false,
            _ => {}
        }
    }
    true
}

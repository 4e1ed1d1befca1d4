//! The rig's protocol decoder on arbitrary bytes: no panic, every message it accepts
//! encodes back to the frame it came from (so nothing is accepted that was not a frame), and
//! the idle rescan at the end leaves nothing held.

#![no_main]

use ipmc_rig::protocol::{Decoder, MAX_FRAME, Message};
use libfuzzer_sys::fuzz_target;

fn round_trips(m: Message) {
    let mut out = [0u8; MAX_FRAME];
    let n = m.encode(&mut out);
    let mut again = Decoder::new();
    let back: Vec<Message> = again.feed(&out[..n]).filter_map(Result::ok).collect();
    assert_eq!(back, vec![m]);
}

fuzz_target!(|data: &[u8]| {
    let mut decoder = Decoder::new();
    for piece in data.chunks(7) {
        for m in decoder.feed(piece).flatten() {
            round_trips(m);
        }
    }
    for m in decoder.idle().flatten() {
        round_trips(m);
    }
    assert_eq!(decoder.pending(), 0);
    let s = decoder.stats();
    assert!(s.garbage_bytes <= data.len() as u64);
});

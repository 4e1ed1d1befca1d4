//! A byte stream back into messages, resynchronising after garbage.

use super::{DecodeError, MAX_FRAME, Message, SYNC, crc16, is_candidate};

/// What a [`Decoder`] has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames with a valid CRC (messages and [`DecodeError`]s).
    pub frames: u64,
    /// Bytes skipped while looking for a frame start.
    pub garbage_bytes: u64,
    /// Candidate frames rejected for their header or CRC, or dropped at an idle rescan.
    pub bad_frames: u64,
}

/// A byte-stream decoder with resynchronisation; it allocates nothing.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            stats: DecoderStats::default(),
        }
    }

    /// What it has seen so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Bytes held: the start of a frame not yet complete (0 when none).
    pub fn pending(&self) -> usize {
        self.len
    }

    /// The messages in `bytes` (with what was buffered before), in order; bytes of an
    /// unfinished frame stay buffered for the next call.
    pub fn feed<'a>(&'a mut self, bytes: &'a [u8]) -> Feed<'a> {
        Feed {
            decoder: self,
            bytes,
            pos: 0,
        }
    }

    /// The line has been idle (or the stream has ended) with bytes held: nothing more will
    /// complete them, so rescan them, dropping one byte whenever what is held is an incomplete
    /// candidate. Yields the frames found; the decoder is then empty.
    pub fn idle(&mut self) -> Idle<'_> {
        Idle { decoder: self }
    }

    fn reject_first(&mut self) {
        self.stats.bad_frames += 1;
        self.stats.garbage_bytes += 1;
        self.drop_first();
    }

    fn drop_first(&mut self) {
        self.buf.copy_within(1..self.len, 0);
        self.len -= 1;
    }

    /// The next frame in the buffer, or `None` when more bytes are needed.
    fn parse(&mut self) -> Option<Result<Message, DecodeError>> {
        loop {
            if self.len == 0 {
                return None;
            }
            if self.buf[0] != SYNC[0] || (self.len >= 2 && self.buf[1] != SYNC[1]) {
                self.stats.garbage_bytes += 1;
                self.drop_first();
                continue;
            }
            if self.len < 5 {
                return None;
            }
            if !is_candidate(self.buf[2], self.buf[3], self.buf[4]) {
                self.reject_first();
                continue;
            }
            let payload = usize::from(self.buf[4]);
            let total = 7 + payload;
            if self.len < total {
                return None;
            }
            let crc = u16::from_le_bytes([self.buf[5 + payload], self.buf[6 + payload]]);
            if crc != crc16(&self.buf[2..5 + payload]) {
                self.reject_first();
                continue;
            }
            self.stats.frames += 1;
            let msg = Message::decode(self.buf[2], self.buf[3], &self.buf[5..5 + payload]);
            self.buf.copy_within(total..self.len, 0);
            self.len -= total;
            return Some(msg);
        }
    }
}

/// The iterator of [`Decoder::feed`].
pub struct Feed<'a> {
    decoder: &'a mut Decoder,
    bytes: &'a [u8],
    pos: usize,
}

impl Iterator for Feed<'_> {
    type Item = Result<Message, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.decoder.parse() {
                return Some(m);
            }
            let &b = self.bytes.get(self.pos)?;
            self.pos += 1;
            // After `parse` returns `None` the buffer holds a strict prefix of a frame.
            let d = &mut *self.decoder;
            d.buf[d.len] = b;
            d.len += 1;
        }
    }
}

/// The iterator of [`Decoder::idle`].
pub struct Idle<'a> {
    decoder: &'a mut Decoder,
}

impl Iterator for Idle<'_> {
    type Item = Result<Message, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.decoder.parse() {
                return Some(m);
            }
            if self.decoder.len == 0 {
                return None;
            }
            self.decoder.reject_first();
        }
    }
}

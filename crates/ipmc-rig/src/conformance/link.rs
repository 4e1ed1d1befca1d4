//! The raw link the checks speak over: frames out, decoded messages and `ERROR`s in, each
//! stamped on arrival, with the host's patience for an answer.

use crate::protocol::{Decoder, ErrorCode, MAX_FRAME, Message, Telemetry};
use crate::{Error, Result};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// The link to the drive under test.
pub(super) struct Link<R, W> {
    reader: R,
    writer: W,
    decoder: Decoder,
    pending: std::collections::VecDeque<(Instant, Message)>,
    /// The `ERROR`s received, with when.
    pub(super) errors: Vec<(Instant, ErrorCode, u8)>,
    seq: u16,
}

/// How long the checks wait for an answer: patience for a busy host, not a promise checked.
pub(super) const PATIENCE: Duration = Duration::from_millis(500);

impl<R: Read, W: Write> Link<R, W> {
    pub(super) fn new(reader: R, writer: W) -> Self {
        Self {
            reader,
            writer,
            decoder: Decoder::new(),
            pending: Default::default(),
            errors: Vec::new(),
            seq: 0,
        }
    }

    pub(super) fn send(&mut self, m: Message) -> Result<()> {
        let mut f = [0u8; MAX_FRAME];
        let n = m.encode(&mut f);
        self.raw(&f[..n])
    }

    pub(super) fn raw(&mut self, bytes: &[u8]) -> Result<()> {
        self.writer
            .write_all(bytes)
            .and_then(|()| self.writer.flush())
            .map_err(|e| Error::Link {
                what: format!("write failed: {e}"),
            })
    }

    pub(super) fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    /// The next message, waiting at most `timeout`.
    pub(super) fn next(&mut self, timeout: Duration) -> Result<Option<(Instant, Message)>> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 256];
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Ok(Some(m));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            let n = match self.reader.read(&mut buf) {
                Ok(0) => {
                    return Err(Error::Link {
                        what: "the drive closed the link".into(),
                    });
                }
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    // The line is idle: let a held candidate go.
                    let now = Instant::now();
                    let idle: Vec<_> = self.decoder.idle().collect();
                    self.take(now, idle)?;
                    continue;
                }
                Err(e) => {
                    return Err(Error::Link {
                        what: format!("read failed: {e}"),
                    });
                }
            };
            let now = Instant::now();
            let got: Vec<_> = self.decoder.feed(&buf[..n]).collect();
            self.take(now, got)?;
        }
    }

    fn take(
        &mut self,
        now: Instant,
        got: Vec<std::result::Result<Message, crate::protocol::DecodeError>>,
    ) -> Result<()> {
        for m in got {
            match m {
                Ok(Message::Error { code, detail }) => self.errors.push((now, code, detail)),
                Ok(m) => self.pending.push_back((now, m)),
                Err(e) => {
                    return Err(Error::Protocol {
                        what: format!("the drive sent a bad frame: {e}"),
                    });
                }
            }
        }
        Ok(())
    }

    /// The next telemetry, waiting at most `timeout`.
    pub(super) fn telemetry(&mut self, timeout: Duration) -> Result<(Instant, Telemetry)> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next(left)? {
                Some((at, Message::Telemetry(t))) => return Ok((at, t)),
                Some(_) => {}
                None => {
                    return Err(Error::Link {
                        what: format!("no telemetry within {} ms", timeout.as_millis()),
                    });
                }
            }
        }
    }

    /// The first telemetry within `timeout` that satisfies `pred`.
    pub(super) fn until(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&Telemetry) -> bool,
    ) -> Result<Option<(Instant, Telemetry)>> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            let left = deadline.saturating_duration_since(Instant::now());
            let (at, t) = match self.telemetry(left) {
                Ok(x) => x,
                Err(Error::Link { .. }) if Instant::now() >= deadline => return Ok(None),
                Err(e) => return Err(e),
            };
            if pred(&t) {
                return Ok(Some((at, t)));
            }
        }
        Ok(None)
    }

    /// Sends `CLEAR_FAULTS` with `flags`, again while the drive refuses it (it measures its zeros
    /// for the first 64 ms after a reset); returns the accepted command's `seq`.
    pub(super) fn arm_raw(&mut self, flags: u8) -> Result<u16> {
        let start = Instant::now();
        loop {
            let seq = self.next_seq();
            self.errors.clear();
            self.send(Message::ClearFaults { seq, flags })?;
            let _ = self.until(PATIENCE, |t| t.ack == seq)?;
            let refused = self
                .errors
                .iter()
                .any(|&(_, c, d)| c == ErrorCode::Refused && d == 0x04);
            if !refused || start.elapsed() > Duration::from_secs(2) {
                return Ok(seq);
            }
        }
    }
}

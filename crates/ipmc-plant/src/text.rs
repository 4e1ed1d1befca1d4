//! Reading text input in bounded memory: [`LineLimited`].

use std::io::Read;

/// The longest line [`LineLimited`] passes by default (bytes): 1 MiB, far beyond any CSV row
/// of numbers.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// A reader that fails with [`std::io::ErrorKind::InvalidData`] once a line (the bytes
/// between two `\n`) grows beyond a limit, so that a parser buffering a line (a CSV reader)
/// cannot be made to buffer without bound by input with no newline (`/dev/zero`).
///
/// ```
/// use std::io::Read;
/// use ipmc_plant::text::LineLimited;
///
/// let mut ok = String::new();
/// LineLimited::new("a,b\n1,2\n".as_bytes(), 8).read_to_string(&mut ok).unwrap();
/// assert_eq!(ok, "a,b\n1,2\n");
/// let mut long = Vec::new();
/// let err = LineLimited::new(&[0u8; 100][..], 8).read_to_end(&mut long).unwrap_err();
/// assert_eq!(err.kind(), std::io::ErrorKind::InvalidData);
/// ```
#[derive(Debug)]
pub struct LineLimited<R> {
    inner: R,
    limit: usize,
    /// Bytes since the last newline.
    current: usize,
}

impl<R: Read> LineLimited<R> {
    /// Wraps `inner`, allowing lines of at most `limit` bytes (without the newline).
    pub fn new(inner: R, limit: usize) -> Self {
        Self {
            inner,
            limit,
            current: 0,
        }
    }

    /// Wraps `inner` with the limit [`MAX_LINE_BYTES`].
    pub fn with_default_limit(inner: R) -> Self {
        Self::new(inner, MAX_LINE_BYTES)
    }
}

impl<R: Read> Read for LineLimited<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            if b == b'\n' {
                self.current = 0;
            } else {
                self.current += 1;
                if self.current > self.limit {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        format!(
                            "a line longer than {} bytes (is this a text file with newlines?)",
                            self.limit
                        ),
                    ));
                }
            }
        }
        Ok(n)
    }
}

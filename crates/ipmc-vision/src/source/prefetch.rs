//! The threads decoding an image directory ahead of the reader.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use image::GrayImage;

use super::decode::{DecodeLimit, DecodeScratch, decode_gray_into};
use super::producer::Producer;
use crate::{Error, Result};

/// The threads decoding an image directory ahead of the reader.
///
/// Thread k decodes frames `start + k`, `start + k + N`, … (a [`Producer`] each), so the
/// reader, taking the threads in turn, gets the frames in order.
pub(super) struct Prefetch {
    /// The first frame decoded ahead.
    start: usize,
    threads: Vec<Producer>,
}

impl Prefetch {
    /// Starts `threads` threads (fewer when fewer frames remain) decoding `files[start..]`;
    /// `None` when the system would not start them.
    pub(super) fn start(
        files: &Arc<[PathBuf]>,
        start: usize,
        threads: usize,
        limit: DecodeLimit,
    ) -> Option<Self> {
        let n = threads.min(files.len().saturating_sub(start)).max(1);
        let mut producers = Vec::with_capacity(n);
        for k in 0..n {
            let files = Arc::clone(files);
            let mut indices = (start + k..files.len()).step_by(n);
            let mut scratch = DecodeScratch::default();
            let producer = Producer::spawn(format!("ipmc-decode-{k}"), true, move |frame| {
                let Some(index) = indices.next() else {
                    return Ok(None);
                };
                decode_gray_into(&files[index], index, frame, &mut scratch, limit)
                    .map(|()| Some(index))
            });
            // Dropping `producers` stops the threads already started.
            producers.push(producer.ok()?);
        }
        Some(Self {
            start,
            threads: producers,
        })
    }

    /// Frame `index` (the next in order) into `frame`.
    pub(super) fn take(&mut self, index: usize, frame: &mut GrayImage, path: &Path) -> Result<()> {
        let k = (index - self.start) % self.threads.len();
        match self.threads[k].take(frame) {
            Some(Ok(Some(i))) if i == index => Ok(()),
            Some(Err(e)) => Err(e),
            // The thread ended early or out of turn: it panicked on this file.
            _ => Err(Error::Decode {
                path: path.to_path_buf(),
                message: format!("frame {index}: the decoder failed (its thread stopped)"),
            }),
        }
    }
}

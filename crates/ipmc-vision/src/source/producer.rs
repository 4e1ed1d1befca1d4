//! Reading ahead: a thread filling frame buffers ahead of the reader, in order.

use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::thread::JoinHandle;

use image::GrayImage;

use crate::Result;

/// Frame buffers a reading thread may own: one it fills while the reader holds the one before
/// and the next waits in the channel. With one, every frame would wait for its buffer to come
/// back (two thread wake-ups, ~0.1 ms on a VM, per frame); more would only hold more memory.
pub(super) const BUFFERS_PER_THREAD: usize = 2;

/// What a reading thread hands over: a frame and its index, the end, or an error.
type Produced = Result<Option<(usize, GrayImage)>>;

/// A thread filling frame buffers ahead of the reader, in order: it sends each frame on a
/// one-slot channel and gets a buffer back for each one taken, so it owns at most
/// [`BUFFERS_PER_THREAD`] and allocates none after the first.
pub(super) struct Producer {
    frames: Option<Receiver<Produced>>,
    buffers: Option<SyncSender<GrayImage>>,
    thread: Option<JoinHandle<()>>,
    /// Join the thread on drop (it must not be able to block for long).
    join_on_drop: bool,
}

impl Producer {
    /// Starts a thread calling `fill` for each frame until it returns the end or an error (both
    /// handed over) or the reader is gone.
    pub(super) fn spawn(
        name: String,
        join_on_drop: bool,
        mut fill: impl FnMut(&mut GrayImage) -> Result<Option<usize>> + Send + 'static,
    ) -> std::io::Result<Self> {
        let (frame_tx, frame_rx) = std::sync::mpsc::sync_channel(1);
        let (buffer_tx, buffer_rx) = std::sync::mpsc::sync_channel(BUFFERS_PER_THREAD);
        let thread = std::thread::Builder::new().name(name).spawn(move || {
            let mut owned = 0;
            loop {
                let mut frame = match buffer_rx.try_recv() {
                    Ok(buffer) => buffer,
                    Err(TryRecvError::Empty) if owned < BUFFERS_PER_THREAD => {
                        owned += 1;
                        GrayImage::new(0, 0)
                    }
                    // Every buffer is out: one comes back as soon as the reader takes a frame.
                    Err(TryRecvError::Empty) => match buffer_rx.recv() {
                        Ok(buffer) => buffer,
                        Err(_) => return,
                    },
                    Err(TryRecvError::Disconnected) => return,
                };
                let produced = fill(&mut frame).map(|read| read.map(|index| (index, frame)));
                let more = matches!(produced, Ok(Some(_)));
                if frame_tx.send(produced).is_err() || !more {
                    return;
                }
            }
        })?;
        Ok(Self {
            frames: Some(frame_rx),
            buffers: Some(buffer_tx),
            thread: Some(thread),
            join_on_drop,
        })
    }

    /// The next thing the thread hands over, with a frame moved into `frame`, whose previous
    /// buffer goes back to the thread; `None` if the thread stopped without a word (it
    /// panicked).
    pub(super) fn take(&mut self, frame: &mut GrayImage) -> Option<Result<Option<usize>>> {
        let produced = self.frames.as_ref()?.recv().ok()?;
        Some(produced.map(|read| {
            read.map(|(index, image)| {
                let previous = std::mem::replace(frame, image);
                if let Some(buffers) = &self.buffers {
                    // Never full (the thread owns at most that many); fails only if the
                    // thread is gone.
                    let _ = buffers.try_send(previous);
                }
                index
            })
        }))
    }
}

impl Drop for Producer {
    fn drop(&mut self) {
        // Without the reader's ends of the channels the thread's next hand-over (or wait for a
        // buffer) fails and it returns, after at most the frame it is filling.
        self.frames = None;
        self.buffers = None;
        if let Some(thread) = self.thread.take()
            && self.join_on_drop
        {
            let _ = thread.join();
        }
    }
}

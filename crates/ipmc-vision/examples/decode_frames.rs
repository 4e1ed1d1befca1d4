//! Reads every frame of a source and does nothing else: the decoders' own throughput, the
//! ceiling of `ipmc track` on the same frames.
//!
//! ```sh
//! cargo run --release -p ipmc-vision --example decode_frames -- DIR_OR_Y4M [DECODE_THREADS]
//! ```
//!
//! Prints the frames read, the wall time, frames per second and milliseconds per frame.
//! With 1 thread the time per frame is the decoding time of one frame on one core.

use std::path::Path;
use std::time::Instant;

use ipmc_vision::source::{GrayImage, SourceOptions, open_frames_with};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: decode_frames DIR_OR_Y4M [DECODE_THREADS]")?;
    let options = match args.next() {
        Some(n) => SourceOptions::builder()
            .decode_threads(n.parse()?)
            .build()?,
        None => SourceOptions::default(),
    };
    let started = Instant::now();
    let mut source = open_frames_with(Path::new(&path), &options)?;
    let mut frame = GrayImage::new(0, 0);
    let mut frames = 0usize;
    // A checksum of one pixel per frame, so that no read can be skipped.
    let mut sum = 0u64;
    while source.read_next_into(&mut frame)?.is_some() {
        frames += 1;
        sum += u64::from(frame.as_raw()[frame.as_raw().len() / 2]);
    }
    let wall_s = started.elapsed().as_secs_f64();
    println!(
        "{path}: {frames} frames of {}x{} in {wall_s:.3} s with {} decode thread(s): \
         {:.1} frames/s, {:.3} ms/frame (checksum {sum})",
        source.width(),
        source.height(),
        options.decode_threads(),
        frames as f64 / wall_s,
        1e3 * wall_s / frames.max(1) as f64,
    );
    Ok(())
}

//! Frame decoding through an image-directory source (`ipmc track --frames DIR`): the first
//! byte picks the file's extension, the rest is the file; two copies make a two-frame
//! sequence (read by one and by two decoding threads). Frames of the first frame's size, or
//! a typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;
use ipmc_vision::source::{FrameSource, ImageSequence, SourceOptions};

#[path = "scratch.rs"]
mod scratch;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    thread_local! {
        static DIR: std::path::PathBuf = scratch::scratch_dir("frames");
    }
    DIR.with(|dir| {
        for e in std::fs::read_dir(dir).expect("ls") {
            let _ = std::fs::remove_file(e.expect("entry").path());
        }
        let ext = ["png", "jpg", "tif", "bmp"][usize::from(pick) % 4];
        std::fs::write(dir.join(format!("f_0.{ext}")), bytes).expect("write");
        std::fs::write(dir.join(format!("f_1.{ext}")), bytes).expect("write");
        for threads in [1, 2] {
            let options = SourceOptions::builder()
                .decode_threads(threads)
                .memory_budget_bytes(64 << 20)
                .build()
                .expect("valid options");
            let Ok(mut seq) = ImageSequence::open_with(dir, &options) else {
                continue;
            };
            let (w, h) = (seq.width(), seq.height());
            assert!(w > 0 && h > 0);
            let mut frame = image::GrayImage::new(0, 0);
            while let Ok(Some(_)) = seq.read_next_into(&mut frame) {
                assert_eq!(frame.dimensions(), (w, h));
            }
        }
    });
});

//! The YUV4MPEG2 reader on a stream (`ipmc track --frames -`): frames of the header's size,
//! then the end or a typed error; never a panic, a hang or an allocation beyond the budget.
#![no_main]
use libfuzzer_sys::fuzz_target;
use ipmc_vision::source::{FrameSource, SourceOptions, Y4mSource};

fuzz_target!(|data: &[u8]| {
    // Both the caller's-thread reader and the read-ahead thread.
    for threads in [1, 2] {
        let options = SourceOptions::builder()
            .decode_threads(threads)
            .memory_budget_bytes(64 << 20)
            .build()
            .expect("valid options");
        let Ok(mut src) = Y4mSource::from_reader_with(std::io::Cursor::new(data.to_vec()), "-", &options) else {
            continue;
        };
        let (w, h) = (src.width(), src.height());
        let mut frame = image::GrayImage::new(0, 0);
        let mut frames = 0usize;
        loop {
            match src.read_next_into(&mut frame) {
                Ok(Some(_)) => {
                    assert_eq!(frame.dimensions(), (w, h));
                    frames += 1;
                    assert!(frames <= data.len(), "more frames than bytes");
                }
                Ok(None) | Err(_) => break,
            }
        }
    }
});

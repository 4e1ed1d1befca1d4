//! Decoding one image file to 8-bit luma, within a size and memory limit.

use std::io::BufReader;
use std::path::Path;

use image::GrayImage;
use image::ImageDecoder;

use super::SourceOptions;
use crate::error::io_error;
use crate::{Error, Result};
/// Largest decoded image accepted (bytes, all channels and bit depths): `image`'s own default
/// allocation limit, so a corrupt header cannot make us allocate gigabytes.
pub(super) const MAX_DECODED_BYTES: u64 = 512 << 20;

/// What an image file may decode to: the size of the sequence's frames once known (a file
/// of another size is refused before it is decoded), and a cap on the decoded bytes.
#[derive(Debug, Clone, Copy)]
pub(super) struct DecodeLimit {
    /// The sequence's frame size (px), once the first frame is decoded.
    pub(super) size: Option<(u32, u32)>,
    /// Largest decoded image (bytes, all channels and bit depths).
    pub(super) max_bytes: u64,
    /// The budget the source was opened with, for the messages.
    pub(super) budget: SourceOptions,
}

/// Reusable buffers of one decoding thread.
#[derive(Debug, Default)]
pub(super) struct DecodeScratch {
    /// 16-bit samples before they are scaled to 8 bits.
    wide: Vec<u8>,
}

/// Bytes read from an image file at a time: few system calls, a small fraction of a frame.
const FILE_BUFFER_BYTES: usize = 64 << 10;

/// Decodes the image file `path` (frame `index`) to 8-bit luma into `frame`, reusing its
/// buffer for 8- and 16-bit grayscale files.
pub(super) fn decode_gray_into(
    path: &Path,
    index: usize,
    frame: &mut GrayImage,
    scratch: &mut DecodeScratch,
    limit: DecodeLimit,
) -> Result<()> {
    let bad = |message: String| Error::Decode {
        path: path.to_path_buf(),
        message: format!("frame {index}: {message}"),
    };
    let file = std::fs::File::open(path).map_err(|e| io_error(path, e))?;
    let mut reader = image::ImageReader::new(BufReader::with_capacity(FILE_BUFFER_BYTES, file));
    if let Ok(format) = image::ImageFormat::from_path(path) {
        reader.set_format(format);
    }
    let reader = reader
        .with_guessed_format()
        .map_err(|e| io_error(path, e))?;
    let decoder = reader.into_decoder().map_err(|e| bad(e.to_string()))?;
    let (w, h) = decoder.dimensions();
    if let Some((width, height)) = limit.size
        && (w, h) != (width, height)
    {
        // Refused before decoding: a huge odd frame costs no memory.
        return Err(Error::FrameSize {
            path: path.to_path_buf(),
            width,
            height,
            found_width: w,
            found_height: h,
        });
    }
    if limit.size.is_none() {
        // The first frame: refused from its header, before its pixels are allocated, when a
        // sequence of its size would not fit the budget.
        limit.budget.check_budget(path, w, h)?;
    }
    let total = decoder.total_bytes();
    if total > limit.max_bytes {
        if limit.max_bytes < MAX_DECODED_BYTES {
            return Err(Error::MemoryBudget {
                path: path.to_path_buf(),
                width: w,
                height: h,
                needed_bytes: total,
                budget_bytes: limit.budget.memory_budget_bytes,
            });
        }
        return Err(bad(format!("a {w}x{h} px image is too large to decode")));
    }
    let (pixels, total) = (w as usize * h as usize, total as usize);
    match decoder.color_type() {
        image::ColorType::L8 => {
            let mut buf = std::mem::take(frame).into_raw();
            buf.resize(pixels, 0);
            decoder
                .read_image(&mut buf)
                .map_err(|e| bad(e.to_string()))?;
            *frame = GrayImage::from_raw(w, h, buf)
                .ok_or_else(|| bad("the decoder returned too few pixels".to_owned()))?;
        }
        image::ColorType::L16 => {
            scratch.wide.resize(total, 0);
            decoder
                .read_image(&mut scratch.wide)
                .map_err(|e| bad(e.to_string()))?;
            if frame.dimensions() != (w, h) {
                *frame = GrayImage::new(w, h);
            }
            // `read_image` writes native-endian samples; round(v / 257) as `image` scales.
            for (dst, src) in frame.iter_mut().zip(scratch.wide.chunks_exact(2)) {
                let v = u32::from(u16::from_ne_bytes([src[0], src[1]]));
                *dst = ((v + 128) / 257) as u8;
            }
        }
        _ => {
            let image =
                image::DynamicImage::from_decoder(decoder).map_err(|e| bad(e.to_string()))?;
            *frame = image.into_luma8();
        }
    }
    Ok(())
}

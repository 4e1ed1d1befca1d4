use super::decode::{DecodeLimit, DecodeScratch, MAX_DECODED_BYTES, decode_gray_into};
use super::natural::{file_name, natural_cmp};
use super::producer::BUFFERS_PER_THREAD;
use super::*;
use image::{ImageBuffer, Luma, Rgb, RgbImage};
use std::io::Cursor;
use std::io::Read;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering as AtomicOrdering};

/// A fresh temporary directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, AtomicOrdering::Relaxed);
        let dir = std::env::temp_dir().join(format!(
            "ipmc-vision-test-source-{tag}-{}-{n}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A 5×3 gradient, different per `seed`.
fn gradient(seed: u8) -> GrayImage {
    GrayImage::from_fn(5, 3, |x, y| {
        Luma([seed.wrapping_add((10 * x + 50 * y) as u8)])
    })
}

fn read_all(source: &mut dyn FrameSource) -> Vec<GrayImage> {
    let mut frame = GrayImage::new(0, 0);
    let mut out = Vec::new();
    while let Some(i) = source.read_next_into(&mut frame).unwrap() {
        assert_eq!(i, out.len());
        out.push(frame.clone());
    }
    out
}

#[test]
fn natural_order() {
    let mut names = vec![
        "frame_10.png",
        "frame_2.png",
        "frame_1.png",
        "frame_02.png",
        "frame_002.png",
        "Frame_3.png",
        "frame_99999999999999999999999.png",
        "frame_100.png",
        "a.png",
        "frame_2a.png",
        "frame_2.jpg",
    ];
    names.sort_by(|a, b| natural_cmp(a, b));
    assert_eq!(
        names,
        [
            "Frame_3.png",
            "a.png",
            "frame_1.png",
            // Equal numbers, so the text after them decides; only then the leading zeros.
            "frame_2.jpg",
            "frame_002.png",
            "frame_02.png",
            "frame_2.png",
            "frame_2a.png",
            "frame_10.png",
            "frame_100.png",
            "frame_99999999999999999999999.png",
        ]
    );
}

#[test]
fn directory_in_natural_order_ignoring_other_files() {
    let dir = TempDir::new("order");
    for (i, name) in ["f_10.png", "f_2.PNG", "f_1.png"].iter().enumerate() {
        gradient(i as u8)
            .save_with_format(dir.join(name), image::ImageFormat::Png)
            .unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
    std::fs::write(dir.join("f_0.csv"), "t_s\n").unwrap();
    std::fs::create_dir(dir.join("sub.png")).unwrap();

    let mut seq = ImageSequence::open(&dir.0).unwrap();
    let names: Vec<_> = seq.files().iter().map(|f| file_name(f)).collect();
    assert_eq!(names, ["f_1.png", "f_2.PNG", "f_10.png"]);
    assert_eq!((seq.width(), seq.height()), (5, 3));
    assert_eq!(seq.frame_count(), Some(3));
    assert_eq!(seq.fps(), None);
    assert_eq!(seq.path(), dir.0);
    assert_eq!(seq.frame_name(1), "f_2.PNG");
    let frames = read_all(&mut seq);
    assert_eq!(frames, [gradient(2), gradient(1), gradient(0)]);
    // The end is sticky.
    assert_eq!(seq.read_next_into(&mut GrayImage::new(1, 1)).unwrap(), None);
}

#[test]
fn gray_rgb_and_16_bit_png() {
    let dir = TempDir::new("png");
    gradient(7).save(dir.join("a_0.png")).unwrap();
    let rgb = RgbImage::from_fn(5, 3, |x, _| match x {
        0 => Rgb([255, 0, 0]),
        1 => Rgb([0, 255, 0]),
        2 => Rgb([0, 0, 255]),
        _ => Rgb([77, 77, 77]),
    });
    rgb.save(dir.join("a_1.png")).unwrap();
    let deep: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_fn(5, 3, |x, _| {
        Luma([[0, 25_700, 65_535, 1000, 128][x as usize]])
    });
    deep.save(dir.join("a_2.png")).unwrap();

    let mut seq = open_frames(&dir.0).unwrap();
    let frames = read_all(seq.as_mut());
    assert_eq!(frames[0], gradient(7));
    let row: Vec<u8> = (0..5).map(|x| frames[1][(x, 1)][0]).collect();
    // Rec. 709 luma: 0.2126 R + 0.7152 G + 0.0722 B, truncated.
    assert_eq!(row, [54, 182, 18, 77, 77]);
    let row: Vec<u8> = (0..5).map(|x| frames[2][(x, 2)][0]).collect();
    // round(v / 257)
    assert_eq!(row, [0, 100, 255, 4, 0]);
}

#[test]
fn jpeg_bmp_and_tiff_decode() {
    let dir = TempDir::new("formats");
    let flat = GrayImage::from_pixel(16, 8, Luma([120]));
    flat.save(dir.join("b_1.jpg")).unwrap();
    RgbImage::from_pixel(16, 8, Rgb([120, 120, 120]))
        .save(dir.join("b_2.jpeg"))
        .unwrap();
    let bmp = GrayImage::from_fn(16, 8, |x, y| Luma([(x * 8 + y) as u8]));
    RgbImage::from_fn(16, 8, |x, y| {
        let v = (x * 8 + y) as u8;
        Rgb([v, v, v])
    })
    .save(dir.join("b_3.bmp"))
    .unwrap();
    bmp.save(dir.join("b_4.tif")).unwrap();
    bmp.save(dir.join("b_5.TIFF")).unwrap();

    let mut seq = ImageSequence::open(&dir.0).unwrap();
    assert_eq!(seq.files().len(), 5);
    let frames = read_all(&mut seq);
    for jpeg in &frames[..2] {
        assert!(jpeg.pixels().all(|p| p[0].abs_diff(120) <= 1), "{jpeg:?}");
    }
    assert_eq!(frames[2], bmp);
    assert_eq!(frames[3], bmp);
    assert_eq!(frames[4], bmp);
}

#[test]
fn missing_or_not_a_directory_is_io() {
    let dir = TempDir::new("missing");
    let missing = dir.join("nope");
    assert!(matches!(
        ImageSequence::open(&missing),
        Err(Error::Io { path, .. }) if path == missing
    ));
    assert!(matches!(open_frames(&missing), Err(Error::Io { path, .. }) if path == missing));
    let file = dir.join("file.png");
    gradient(0).save(&file).unwrap();
    assert!(matches!(ImageSequence::open(&file), Err(Error::Io { path, .. }) if path == file));
}

#[test]
fn directory_without_images() {
    let dir = TempDir::new("empty");
    assert!(matches!(
        ImageSequence::open(&dir.0),
        Err(Error::NoImages { dir: d }) if d == dir.0
    ));
    std::fs::write(dir.join("readme.md"), "# frames go here").unwrap();
    assert!(matches!(open_frames(&dir.0), Err(Error::NoImages { .. })));
}

#[test]
fn truncated_png_names_the_file() {
    let dir = TempDir::new("truncated");
    gradient(0).save(dir.join("c_1.png")).unwrap();
    gradient(1).save(dir.join("c_2.png")).unwrap();
    let bytes = std::fs::read(dir.join("c_2.png")).unwrap();
    std::fs::write(dir.join("c_2.png"), &bytes[..bytes.len() / 2]).unwrap();

    let mut seq = ImageSequence::open(&dir.0).unwrap();
    let mut frame = GrayImage::new(0, 0);
    assert_eq!(seq.read_next_into(&mut frame).unwrap(), Some(0));
    match seq.read_next_into(&mut frame) {
        Err(Error::Decode { path, message }) => {
            assert_eq!(path, dir.join("c_2.png"));
            assert!(message.contains("frame 1"), "{message}");
        }
        other => panic!("{other:?}"),
    }

    // A bad first frame fails at open; so does a text file named like an image.
    std::fs::write(dir.join("c_0.png"), "not a png").unwrap();
    assert!(matches!(
        ImageSequence::open(&dir.0),
        Err(Error::Decode { path, .. }) if path == dir.join("c_0.png")
    ));
}

#[test]
fn different_frame_size_names_the_file() {
    let dir = TempDir::new("size");
    gradient(0).save(dir.join("d_1.png")).unwrap();
    GrayImage::new(6, 3).save(dir.join("d_2.png")).unwrap();
    let mut seq = ImageSequence::open(&dir.0).unwrap();
    let mut frame = GrayImage::new(0, 0);
    seq.read_next_into(&mut frame).unwrap();
    assert_eq!(
        seq.read_next_into(&mut frame),
        Err(Error::FrameSize {
            path: dir.join("d_2.png"),
            width: 5,
            height: 3,
            found_width: 6,
            found_height: 3,
        })
    );
}

/// `n` frames of 24×16 in `dir` (`p_0.png` …), in the formats a lab's camera writes, in
/// turn: 8-bit gray PNG, 16-bit gray PNG, RGB PNG, BMP, TIFF, JPEG.
fn mixed_frames(dir: &TempDir, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let seed = (i * 37) as u32;
            let gray = GrayImage::from_fn(24, 16, |x, y| Luma([(x * 9 + y * 5 + seed) as u8]));
            let ext = ["png", "png", "png", "bmp", "tif", "jpg"][i % 6];
            let path = dir.join(&format!("p_{i}.{ext}"));
            match i % 6 {
                1 => ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(24, 16, |x, y| {
                    Luma([(x * 2711 + y * 1013 + seed * 97) as u16])
                })
                .save(&path)
                .unwrap(),
                2 | 3 => RgbImage::from_fn(24, 16, |x, y| {
                    Rgb([(x * 9 + seed) as u8, (y * 13) as u8, (x + y + seed) as u8])
                })
                .save(&path)
                .unwrap(),
                _ => gray.save(&path).unwrap(),
            }
            path
        })
        .collect()
}

fn open_threads(dir: &TempDir, threads: usize) -> ImageSequence {
    checked_open(
        &dir.0,
        &SourceOptions {
            decode_threads: threads,
            ..SourceOptions::default()
        },
    )
    .unwrap()
}

#[test]
fn decoding_ahead_gives_the_same_frames_in_order() {
    let dir = TempDir::new("prefetch");
    let files = mixed_frames(&dir, 23);
    // What `image` itself makes of each file: the reused-buffer paths must agree.
    let expected: Vec<GrayImage> = files
        .iter()
        .map(|f| image::open(f).unwrap().into_luma8())
        .collect();
    for threads in [1, 2, 3, 8, 64] {
        let mut seq = open_threads(&dir, threads);
        assert_eq!(seq.decode_threads(), threads);
        assert!(read_all(&mut seq) == expected, "{threads} threads");
        assert_eq!(seq.read_next_into(&mut GrayImage::new(0, 0)).unwrap(), None);
    }
    assert!(matches!(
        checked_open(
            &dir.0,
            &SourceOptions {
                decode_threads: 0,
                ..SourceOptions::default()
            }
        ),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "decode_threads",
            ..
        }))
    ));
    assert!(SourceOptions::default().decode_threads >= 1);
}

#[test]
fn sixteen_bit_gray_scales_as_image_does() {
    let dir = TempDir::new("deep");
    // Every 16-bit value once.
    let deep: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(256, 256, |x, y| Luma([(y * 256 + x) as u16]));
    deep.save(dir.join("deep.png")).unwrap();
    let mut frame = GrayImage::new(0, 0);
    let mut scratch = DecodeScratch::default();
    decode_gray_into(
        &dir.join("deep.png"),
        0,
        &mut frame,
        &mut scratch,
        DecodeLimit {
            size: None,
            max_bytes: MAX_DECODED_BYTES,
            budget: SourceOptions::default(),
        },
    )
    .unwrap();
    let via_image = image::DynamicImage::ImageLuma16(deep).into_luma8();
    assert!(frame == via_image);
}

#[test]
fn one_thread_reuses_the_callers_buffer() {
    let dir = TempDir::new("reuse");
    for i in 0..4 {
        gradient(i).save(dir.join(&format!("r_{i}.png"))).unwrap();
    }
    let mut seq = open_threads(&dir, 1);
    let mut frame = GrayImage::new(0, 0);
    seq.read_next_into(&mut frame).unwrap();
    let buffer = frame.as_ptr();
    for i in 1..4 {
        assert_eq!(seq.read_next_into(&mut frame).unwrap(), Some(i));
        assert_eq!(frame, gradient(i as u8));
        assert_eq!(
            frame.as_ptr(),
            buffer,
            "frame {i} was decoded into a new buffer"
        );
    }
}

#[test]
fn a_bad_file_mid_sequence_is_reported_in_order() {
    let dir = TempDir::new("corrupt");
    let files = mixed_frames(&dir, 14);
    // Frame 7 truncated (a 16-bit PNG cut in half), frame 10 of another size.
    let bytes = std::fs::read(&files[7]).unwrap();
    std::fs::write(&files[7], &bytes[..bytes.len() / 2]).unwrap();
    for threads in [1, 2, 3, 5] {
        let mut seq = open_threads(&dir, threads);
        let mut frame = GrayImage::new(0, 0);
        for i in 0..7 {
            assert_eq!(
                seq.read_next_into(&mut frame).unwrap(),
                Some(i),
                "{threads}"
            );
        }
        // The error names the file and the frame, and a retry fails the same way.
        for _ in 0..2 {
            match seq.read_next_into(&mut frame) {
                Err(Error::Decode { path, message }) => {
                    assert_eq!(path, files[7], "{threads} threads");
                    assert!(message.contains("frame 7"), "{message}");
                }
                other => panic!("{threads} threads: {other:?}"),
            }
        }
    }
    std::fs::write(&files[7], &bytes).unwrap();
    GrayImage::new(5, 5).save(&files[10]).unwrap();
    for threads in [1, 2, 4] {
        let mut seq = open_threads(&dir, threads);
        let mut frame = GrayImage::new(0, 0);
        for i in 0..10 {
            assert_eq!(
                seq.read_next_into(&mut frame).unwrap(),
                Some(i),
                "{threads}"
            );
        }
        assert!(matches!(
            seq.read_next_into(&mut frame),
            Err(Error::FrameSize { path, found_width: 5, .. }) if path == files[10]
        ));
    }
}

#[test]
fn dropping_mid_stream_stops_the_threads() {
    let dir = TempDir::new("drop");
    mixed_frames(&dir, 40);
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let dir_path = dir.0.clone();
    std::thread::spawn(move || {
        let options = SourceOptions {
            decode_threads: 4,
            ..SourceOptions::default()
        };
        // Dropped before reading, after the first frame (the threads fill their slots
        // and wait), and in the middle.
        for reads in [0, 1, 2, 9] {
            let mut seq = checked_open(&dir_path, &options).unwrap();
            let mut frame = GrayImage::new(0, 0);
            for _ in 0..reads {
                seq.read_next_into(&mut frame).unwrap();
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
            drop(seq);
        }
        done_tx.send(()).unwrap();
    });
    done_rx
        .recv_timeout(std::time::Duration::from_secs(30))
        .expect("dropping an ImageSequence mid-stream hangs");
}

#[test]
fn read_next_allocates_a_frame() {
    let dir = TempDir::new("next");
    gradient(3).save(dir.join("e.bmp")).unwrap();
    let mut seq = ImageSequence::open(&dir.0).unwrap();
    assert_eq!(seq.read_next().unwrap(), Some((0, gradient(3))));
    assert_eq!(seq.read_next().unwrap(), None);
}

/// A Y4M stream of `frames` frames, each with luma `luma(i)` and `chroma` bytes of 0x80.
fn y4m(header: &str, frames: &[Vec<u8>], chroma: usize) -> Vec<u8> {
    let mut out = format!("{header}\n").into_bytes();
    for (i, luma) in frames.iter().enumerate() {
        out.extend_from_slice(if i % 2 == 0 {
            b"FRAME\n"
        } else {
            b"FRAME Ixyz\n"
        });
        out.extend_from_slice(luma);
        out.extend(std::iter::repeat_n(0x80, chroma));
    }
    out
}

/// A Y4M source read on the calling thread (the buffer tests below rely on it).
fn y4m_source(bytes: Vec<u8>) -> Result<Y4mSource> {
    y4m_source_with(bytes, 1)
}

fn y4m_source_with(bytes: Vec<u8>, decode_threads: usize) -> Result<Y4mSource> {
    checked_from_reader(
        Cursor::new(bytes),
        "clip.y4m",
        &SourceOptions {
            decode_threads,
            ..SourceOptions::default()
        },
    )
}

fn planes(n: usize, len: usize) -> Vec<Vec<u8>> {
    (0..n)
        .map(|i| (0..len).map(|j| (i * 40 + j) as u8).collect())
        .collect()
}

#[test]
fn y4m_mono_like_ffmpeg_gray() {
    let luma = planes(3, 4 * 3);
    let bytes = y4m(
        "YUV4MPEG2 W4 H3 F30000:1001 Ip A1:1 Cmono XYSCSS=mono",
        &luma,
        0,
    );
    let mut src = y4m_source(bytes).unwrap();
    assert_eq!((src.width(), src.height()), (4, 3));
    assert_eq!(src.colourspace(), Y4mColourspace::Mono);
    assert!((src.fps().unwrap() - 29.97).abs() < 1e-3);
    assert_eq!(src.frame_count(), None);
    assert_eq!(src.path(), Path::new("clip.y4m"));
    assert_eq!(src.frame_name(2), "clip.y4m#2");
    let frames = read_all(&mut src);
    assert_eq!(frames.len(), 3);
    for (f, l) in frames.iter().zip(&luma) {
        assert_eq!(f.as_raw(), l);
    }
    assert_eq!(src.read_next_into(&mut GrayImage::new(4, 3)).unwrap(), None);
}

#[test]
fn y4m_420jpeg_skips_chroma_and_reuses_the_frame() {
    // Odd sizes: chroma planes are ceil(w/2) × ceil(h/2) = 3 × 2.
    let luma = planes(2, 5 * 3);
    let bytes = y4m("YUV4MPEG2 W5 H3 F60:1 C420jpeg", &luma, 2 * 3 * 2);
    let mut src = y4m_source(bytes).unwrap();
    assert_eq!(src.fps(), Some(60.0));
    let mut frame = GrayImage::new(5, 3);
    let buffer = frame.as_ptr();
    for l in &luma {
        src.read_next_into(&mut frame).unwrap().unwrap();
        assert_eq!(frame.as_raw(), l);
        assert_eq!(frame.as_ptr(), buffer, "the frame's buffer is reused");
    }
    assert_eq!(src.read_next_into(&mut frame).unwrap(), None);

    // No C tag means 420jpeg; no F means no rate; 0:0 is "unknown".
    let bytes = y4m("YUV4MPEG2 W5 H3", &luma, 12);
    let mut src = y4m_source(bytes).unwrap();
    assert_eq!(
        (src.colourspace(), src.fps()),
        (Y4mColourspace::C420Jpeg, None)
    );
    assert_eq!(read_all(&mut src).len(), 2);
    let src = y4m_source(y4m("YUV4MPEG2 W5 H3 F0:0", &luma, 12)).unwrap();
    assert_eq!(src.fps(), None);
}

#[test]
fn y4m_other_colourspaces() {
    let luma = planes(2, 4 * 2);
    for (c, rest) in [
        ("422", 2 * 2 * 2),
        ("444", 16),
        ("444alpha", 24),
        ("420mpeg2", 4),
    ] {
        let bytes = y4m(&format!("YUV4MPEG2 W4 H2 C{c}"), &luma, rest);
        let mut src = y4m_source(bytes).unwrap();
        assert_eq!(src.colourspace().tag(), c);
        let frames = read_all(&mut src);
        assert_eq!(frames.len(), 2, "{c}");
        assert_eq!(frames[1].as_raw(), &luma[1], "{c}");
    }
}

#[test]
fn y4m_mono16_scales_to_8_bits() {
    let values: [u16; 4] = [0, 25_700, 65_535, 1000];
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let bytes = y4m("YUV4MPEG2 W2 H2 F25:1 Cmono16", &[raw.clone(), raw], 0);
    let mut src = y4m_source(bytes).unwrap();
    let frames = read_all(&mut src);
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[1].as_raw(), &[0, 100, 255, 4]);
}

fn decode_message(result: Result<impl std::fmt::Debug>) -> String {
    match result {
        Err(Error::Decode { path, message }) => {
            assert_eq!(path, Path::new("clip.y4m"));
            message
        }
        other => panic!("expected Decode, got {other:?}"),
    }
}

#[test]
fn truncated_y4m_names_the_frame() {
    let luma = planes(3, 4 * 2);
    let full = y4m("YUV4MPEG2 W4 H2 C420", &luma, 4);
    let header = "YUV4MPEG2 W4 H2 C420\n".len();
    let frame_len = "FRAME\n".len() + 8 + 4;
    // Cut inside frame 2's luma, inside its chroma, and inside its FRAME line.
    for (cut, what) in [(6 + 3, "luma"), (6 + 8 + 1, "chroma"), (3, "truncated")] {
        let end = header + 2 * frame_len + "FRAME Ixyz\n".len() - 6 + cut;
        let mut src = y4m_source(full[..end].to_vec()).unwrap();
        let mut frame = GrayImage::new(0, 0);
        assert_eq!(src.read_next_into(&mut frame).unwrap(), Some(0));
        assert_eq!(src.read_next_into(&mut frame).unwrap(), Some(1));
        let message = decode_message(src.read_next_into(&mut frame));
        assert!(
            message.contains("frame 2") && message.contains(what),
            "{message}"
        );
    }
    // Garbage where a frame should start.
    let mut bytes = y4m("YUV4MPEG2 W4 H2 Cmono", &luma[..1], 0);
    bytes.extend_from_slice(b"JUNK\n");
    let mut src = y4m_source(bytes).unwrap();
    let mut frame = GrayImage::new(0, 0);
    src.read_next_into(&mut frame).unwrap();
    let message = decode_message(src.read_next_into(&mut frame));
    assert!(
        message.contains("frame 1") && message.contains("FRAME"),
        "{message}"
    );
}

/// Every read of `src` until the end or the first error: (index, luma) or the error.
fn y4m_reads(src: &mut Y4mSource) -> Vec<Result<(usize, Vec<u8>)>> {
    let mut frame = GrayImage::new(0, 0);
    let mut out = Vec::new();
    loop {
        match src.read_next_into(&mut frame) {
            Ok(Some(i)) => out.push(Ok((i, frame.as_raw().clone()))),
            Ok(None) => return out,
            Err(e) => {
                out.push(Err(e));
                return out;
            }
        }
    }
}

#[test]
fn y4m_reading_ahead_reads_the_same() {
    let luma = planes(4, 5 * 3);
    let mut streams = vec![
        y4m("YUV4MPEG2 W5 H3 Cmono", &luma, 0),
        y4m("YUV4MPEG2 W5 H3 C420jpeg", &luma, 12),
        y4m("YUV4MPEG2 W5 H3", &[], 12),
    ];
    let full = y4m("YUV4MPEG2 W5 H3 C420", &luma, 12);
    // Cut inside frame 2's FRAME line, luma and chroma; garbage for frame 3.
    let frame_2 = "YUV4MPEG2 W5 H3 C420\n".len() + 2 * ("FRAME\n".len() + 15 + 12) + 5;
    for cut in [frame_2 + 2, frame_2 + 5 + 10, frame_2 + 5 + 15 + 6] {
        streams.push(full[..cut].to_vec());
    }
    let mut junk = y4m("YUV4MPEG2 W5 H3 Cmono", &luma[..3], 0);
    junk.extend_from_slice(b"JUNK\n");
    streams.push(junk);
    for bytes in streams {
        let here = y4m_reads(&mut y4m_source(bytes.clone()).unwrap());
        let mut src = y4m_source_with(bytes, 2).unwrap();
        assert!(format!("{src:?}").contains("read_ahead: true"));
        let ahead = y4m_reads(&mut src);
        assert_eq!(ahead, here);
        // The end, or the error, again.
        let again = src.read_next_into(&mut GrayImage::new(0, 0));
        match here.last() {
            Some(Err(e)) => assert_eq!(again.as_ref(), Err(e)),
            _ => assert_eq!(again, Ok(None)),
        }
    }
}

#[test]
fn y4m_reading_ahead_exchanges_three_buffers() {
    let luma = planes(8, 4 * 2);
    let mut src = y4m_source_with(y4m("YUV4MPEG2 W4 H2 Cmono", &luma, 0), 3).unwrap();
    let mut frame = GrayImage::new(4, 2);
    let mut buffers = vec![frame.as_ptr()];
    for l in &luma {
        src.read_next_into(&mut frame).unwrap().unwrap();
        assert_eq!(frame.as_raw(), l);
        if !buffers.contains(&frame.as_ptr()) {
            buffers.push(frame.as_ptr());
        }
    }
    // At most the caller's and the thread's two, in turn: none allocated per frame.
    assert!(buffers.len() <= 1 + BUFFERS_PER_THREAD, "{buffers:?}");
}

/// Serves `bytes`, then blocks forever: a pipe whose writer stalled.
struct StalledPipe(Cursor<Vec<u8>>, std::sync::mpsc::Receiver<()>);

impl Read for StalledPipe {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self.0.read(buf)? {
            0 => {
                // Never sent: wait until the test ends.
                let _ = self.1.recv();
                Ok(0)
            }
            n => Ok(n),
        }
    }
}

#[test]
fn y4m_dropping_mid_stream_does_not_hang() {
    let dir = TempDir::new("y4m-drop");
    let luma = planes(6, 4 * 2);
    let clip = dir.join("clip.y4m");
    std::fs::write(&clip, y4m("YUV4MPEG2 W4 H2 Cmono", &luma, 0)).unwrap();
    let bytes = y4m("YUV4MPEG2 W4 H2 Cmono", &luma[..2], 0);
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let (_never_tx, never_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let options = SourceOptions {
            decode_threads: 2,
            ..SourceOptions::default()
        };
        for reads in [0, 1, 3] {
            let mut src = Y4mSource::open_with(&clip, &options).unwrap();
            let mut frame = GrayImage::new(0, 0);
            for _ in 0..reads {
                src.read_next_into(&mut frame).unwrap();
            }
            drop(src);
        }
        // The thread reading a stalled pipe is left to end with it.
        let pipe = StalledPipe(Cursor::new(bytes), never_rx);
        let mut src = checked_from_reader(pipe, "-", &options).unwrap();
        let mut frame = GrayImage::new(0, 0);
        src.read_next_into(&mut frame).unwrap();
        src.read_next_into(&mut frame).unwrap();
        drop(src);
        done_tx.send(()).unwrap();
    });
    done_rx
        .recv_timeout(std::time::Duration::from_secs(30))
        .expect("dropping a Y4mSource mid-stream hangs");
}

#[test]
fn bad_y4m_headers() {
    for (header, expect) in [
        ("", "empty"),
        ("YUV4MPEG2 W4 H2", "truncated"),
        ("P5\n4 2\n255\n", "not a YUV4MPEG2"),
        ("YUV4MPEG2 H2\n", "no W"),
        ("YUV4MPEG2 W4\n", "no H"),
        ("YUV4MPEG2 W4x H2\n", "width"),
        ("YUV4MPEG2 H2 \u{e9}x\n", "no W"),
        ("YUV4MPEG2 W4 H2 F30\n", "frame rate"),
        ("YUV4MPEG2 W4 H2 F30:0\n", "frame rate"),
        ("YUV4MPEG2 W4 H2 C420p10\n", "colourspace"),
        ("YUV4MPEG2 W100000 H100000\n", "too large"),
    ] {
        let message = decode_message(y4m_source(header.as_bytes().to_vec()));
        assert!(message.contains(expect), "{header:?}: {message}");
    }
    assert!(matches!(
        y4m_source(b"YUV4MPEG2 W0 H2\n".to_vec()),
        Err(Error::ImageTooSmall {
            width: 0,
            height: 2,
            ..
        })
    ));
    // A header line with no newline for kilobytes is garbage, not a long header.
    let mut long = b"YUV4MPEG2 W4 H2 ".to_vec();
    long.extend(std::iter::repeat_n(b'X', 10_000));
    assert!(decode_message(y4m_source(long)).contains("too long"));
}

#[test]
fn frames_beyond_the_memory_budget_are_refused_before_they_are_allocated() {
    let dir = TempDir::new("budget");
    for i in 0..2 {
        GrayImage::new(100, 50)
            .save(dir.0.join(format!("f_{i}.png")))
            .unwrap();
    }
    let options = |threads, budget| SourceOptions {
        decode_threads: threads,
        memory_budget_bytes: budget,
    };
    // 100 × 50 px × (2 · 2 + 4) buffers = 40 000 bytes.
    assert_eq!(frame_memory_bytes(100, 50, 2), 40_000);
    assert!(checked_open(&dir.0, &options(2, 40_000)).is_ok());
    assert!(matches!(
        checked_open(&dir.0, &options(2, 39_999)),
        Err(Error::MemoryBudget {
            width: 100,
            height: 50,
            needed_bytes: 40_000,
            budget_bytes: 39_999,
            ..
        })
    ));
    // Below one decoded image: refused while decoding the first.
    assert!(matches!(
        checked_open(&dir.0, &options(1, 1000)),
        Err(Error::MemoryBudget { .. })
    ));
    assert!(matches!(
        checked_open(&dir.0, &options(1, 0)),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "memory_budget_bytes",
            ..
        }))
    ));
    // A stream: refused at its header.
    let header = b"YUV4MPEG2 W100 H50 Cmono\n".to_vec();
    assert!(matches!(
        checked_from_reader(std::io::Cursor::new(header), "-", &options(1, 10_000)),
        Err(Error::MemoryBudget { .. })
    ));
}

#[test]
fn open_frames_dispatches_on_the_path() {
    let dir = TempDir::new("open");
    let clip = dir.join("clip.Y4M");
    std::fs::write(&clip, y4m("YUV4MPEG2 W4 H2 Cmono", &planes(2, 8), 0)).unwrap();
    let mut src = open_frames(&clip).unwrap();
    assert_eq!(src.path(), clip);
    assert_eq!(read_all(src.as_mut()).len(), 2);
    assert!(matches!(
        Y4mSource::open(dir.join("none.y4m")),
        Err(Error::Io { .. })
    ));

    let other = dir.join("clip.mp4");
    std::fs::write(&other, "mp4").unwrap();
    match open_frames(&other) {
        Err(Error::Decode { path, message }) => {
            assert_eq!(path, other);
            assert!(message.contains(".y4m"), "{message}");
        }
        Err(e) => panic!("{e:?}"),
        Ok(_) => panic!("a .mp4 file opened as frames"),
    }
}

#[test]
fn timestamps_from_fps() {
    let t = Timestamps::from_fps(60.0, 4).unwrap();
    assert_eq!(t.len(), 4);
    approx::assert_abs_diff_eq!(t.t_s()[3], 0.05, epsilon = 1e-15);
    assert!(Timestamps::from_fps(25.0, 0).unwrap().is_empty());
    for fps in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            Timestamps::from_fps(fps, 3),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "fps_hz",
                ..
            }))
        ));
    }
    assert!(Timestamps::new(vec![0.0, 0.0]).is_err());
    assert!(Timestamps::new(vec![0.0, f64::NAN]).is_err());
    assert_eq!(
        Timestamps::new(vec![0.0, 0.5]).unwrap().into_vec(),
        [0.0, 0.5]
    );
}

#[test]
fn timestamps_csv() {
    let dir = TempDir::new("timestamps");
    let path = dir.join("timestamps.csv");
    std::fs::write(&path, "frame,t_s\n0,0.0\n1,0.0166\n2,0.0334\n").unwrap();
    assert_eq!(
        read_timestamps_csv(&path, 3).unwrap(),
        [0.0, 0.0166, 0.0334]
    );
    assert_eq!(
        Timestamps::read_csv(&path, 4),
        Err(Error::FramesMismatch {
            path: path.clone(),
            message: "timestamps.csv has 3 rows for 4 frames".to_owned(),
        })
    );

    let csv_line = |text: &str| {
        std::fs::write(&path, text).unwrap();
        match read_timestamps_csv(&path, 3) {
            Err(Error::Csv { line, message, .. }) => (line, message),
            other => panic!("{other:?}"),
        }
    };
    let (line, message) = csv_line("time\n0\n1\n2\n");
    assert!(line == 1 && message.contains("t_s"), "{message}");
    let (line, message) = csv_line("t_s\n0\n1\n1\n");
    assert!(line == 4 && message.contains("previous"), "{message}");
    let (line, message) = csv_line("t_s\n0\nabc\n2\n");
    assert!(line == 3 && message.contains("t_s"), "{message}");
    let (line, _) = csv_line("t_s\n0\n1\ninf\n");
    assert_eq!(line, 4);
    assert!(matches!(
        read_timestamps_csv(dir.join("none.csv"), 3),
        Err(Error::Io { .. })
    ));
}

/// [`ImageSequence::open_with`] after the check [`SourceOptions`]' builder makes (the tests
/// build bad options directly to see each refused).
fn checked_open(dir: impl AsRef<std::path::Path>, o: &SourceOptions) -> Result<ImageSequence> {
    o.check()?;
    ImageSequence::open_with(dir, o)
}

/// [`Y4mSource::from_reader_with`] after the builder's check.
fn checked_from_reader(
    reader: impl Read + Send + 'static,
    name: &str,
    o: &SourceOptions,
) -> Result<Y4mSource> {
    o.check()?;
    Y4mSource::from_reader_with(reader, name, o)
}

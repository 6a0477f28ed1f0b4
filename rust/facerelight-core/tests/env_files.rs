//! Environment maps read from files: the part of a multi-part EXR that is
//! decoded is the part whose size is checked, before any memory is taken
//! for its pixels; the pixel budget; the format by content, not by name.
//!
//! The allocator of this test binary counts the bytes held, so that a test
//! can bound the peak of a read, and refuses any single allocation over
//! [`MAX_ALLOCATION`]: a reader that allocates a huge part aborts the test
//! instead of taking the machine's memory.

#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use exr::block::writer::ChunksWriter;
use exr::block::UncompressedBlock;
use exr::meta::attribute::{ChannelDescription, IntegerBounds, LineOrder, SampleType};
use exr::meta::header::{Header, ImageAttributes};
use exr::meta::BlockDescription;
use exr::prelude::{Compression, SmallVec};

use facerelight_core::env::{read_env, MAX_ENV_HEIGHT, MAX_ENV_WIDTH};
use facerelight_core::error::{Error, IoError};

/// The largest single allocation this binary makes.
const MAX_ALLOCATION: usize = 1 << 30;

struct Counting;

static HELD: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// A global allocator is an unsafe trait; this one only counts and passes on.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOCATION {
            return std::ptr::null_mut();
        }
        let held = HELD.fetch_add(layout.size(), Ordering::SeqCst) + layout.size();
        PEAK.fetch_max(held, Ordering::SeqCst);
        // SAFETY: the caller's layout, passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        HELD.fetch_sub(layout.size(), Ordering::SeqCst);
        // SAFETY: allocated by `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The tests of this file one at a time: the peak counts every thread.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The most bytes held at once while `f` runs, above those held before.
fn peak_of<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = HELD.load(Ordering::SeqCst);
    PEAK.store(before, Ordering::SeqCst);
    let out = f();
    (out, PEAK.load(Ordering::SeqCst) - before)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("facerelight-env-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn scan_lines(
    name: &str,
    size: (usize, usize),
    channels: &[(&str, SampleType)],
    compression: Compression,
    display: (usize, usize),
) -> Header {
    let list: SmallVec<[ChannelDescription; 5]> = channels
        .iter()
        .map(|(c, t)| ChannelDescription::new(*c, *t, true))
        .collect();
    Header::new(name.into(), size, list)
        .with_encoding(
            compression,
            BlockDescription::ScanLines,
            LineOrder::Increasing,
        )
        .with_shared_attributes(ImageAttributes::new(IntegerBounds::from_dimensions(
            display,
        )))
}

/// A two-part EXR: part 0 a 2 x 1 depth map (Z, float), part 1 an RGB map
/// (half, ZIP) of `rgb` pixels whose every sample is `value`. Each distinct
/// block is compressed once, so a part of 16384² takes a second to write
/// and about a megabyte and a half of file.
fn two_part_exr(path: &Path, rgb: (usize, usize), value: half::f16) {
    let headers: SmallVec<[Header; 3]> = SmallVec::from_vec(vec![
        scan_lines(
            "depth",
            (2, 1),
            &[("Z", SampleType::F32)],
            Compression::Uncompressed,
            rgb,
        ),
        scan_lines(
            "rgb",
            rgb,
            &[
                ("B", SampleType::F16),
                ("G", SampleType::F16),
                ("R", SampleType::F16),
            ],
            Compression::ZIP16,
            rgb,
        ),
    ]);
    let file = BufWriter::new(File::create(path).unwrap());
    exr::block::write(file, headers, true, |meta, writer| {
        let mut cached: Option<((usize, usize), Vec<u8>)> = None;
        for (index_in_header, block) in meta.enumerate_ordered_header_block_indices() {
            let header = &meta.headers[block.layer];
            let samples = block.pixel_size.area() * header.channels.list.len();
            let data: Vec<u8> = if block.layer == 0 {
                vec![0; samples * 4]
            } else {
                std::iter::repeat_n(value.to_ne_bytes(), samples)
                    .flatten()
                    .collect()
            };
            let key = (block.layer, block.pixel_size.1);
            let compressed = match &cached {
                Some((k, bytes)) if *k == key => bytes.clone(),
                _ => {
                    let chunk = UncompressedBlock { index: block, data }
                        .compress_to_chunk(&meta.headers)?;
                    let exr::block::chunk::CompressedBlock::ScanLine(line) = chunk.compressed_block
                    else {
                        unreachable!("scan lines were asked for")
                    };
                    cached = Some((key, line.compressed_pixels_le.clone()));
                    line.compressed_pixels_le
                }
            };
            let chunk = exr::block::chunk::Chunk {
                layer_index: block.layer,
                compressed_block: exr::block::chunk::CompressedBlock::ScanLine(
                    exr::block::chunk::CompressedScanLineBlock {
                        y_coordinate: block.pixel_position.1 as i32,
                        compressed_pixels_le: compressed,
                    },
                ),
            };
            writer.write_chunk(index_in_header, chunk)?;
        }
        Ok(())
    })
    .unwrap();
}

fn message(e: &Error) -> String {
    e.to_string()
}

#[test]
fn a_huge_second_part_is_refused_before_its_pixels_get_memory() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = temp_dir("bomb");
    let path = dir.join("bomb.exr");
    two_part_exr(&path, (16384, 16384), half::f16::ZERO);
    let len = std::fs::metadata(&path).unwrap().len();
    assert!(len < 4 << 20, "{len} bytes");
    // The first part (2 x 1) passes every check; the second is decoded.
    let (result, peak) = peak_of(|| read_env(&path, u64::MAX));
    let e = result.unwrap_err();
    let text = message(&e);
    assert!(matches!(e, Error::Input(_)), "{text}");
    assert!(text.contains("bomb.exr"), "{text}");
    assert!(text.contains("16384x16384"), "{text}");
    assert!(
        text.contains(&format!("{MAX_ENV_WIDTH}x{MAX_ENV_HEIGHT}")),
        "{text}"
    );
    // The headers and the offset tables: far from the part's 4 GiB.
    assert!(peak < 16 << 20, "{peak} bytes held at the peak");
    // Under a budget the part is refused by the budget, as images are.
    let e = read_env(&path, 1 << 20).unwrap_err();
    assert!(message(&e).contains("16384x16384"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_part_decoded_is_the_rgb_part_and_the_budget_applies_to_it() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = temp_dir("parts");
    let path = dir.join("two.exr");
    two_part_exr(&path, (64, 32), half::f16::from_f32(0.5));
    let env = read_env(&path, u64::MAX).unwrap();
    assert_eq!((env.width, env.height), (64, 32));
    assert!(env.data.iter().all(|v| *v == 0.5));
    // 2048 pixels: the part's own size against the budget, not the first part's 2.
    assert!(read_env(&path, 2048).is_ok());
    let e = read_env(&path, 2047).unwrap_err();
    let text = message(&e);
    assert!(
        text.contains("two.exr") && text.contains("64x32 = 2,048 pixels, over the limit of 2,047"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn maps_are_read_by_their_content_not_their_name() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = temp_dir("names");
    let exr = dir.join("sky.hdr");
    two_part_exr(&exr, (16, 8), half::f16::ONE);
    let env = read_env(&exr, u64::MAX).unwrap();
    assert_eq!((env.width, env.height), (16, 8));
    let png = dir.join("sky.exr");
    image::RgbImage::new(16, 8)
        .save_with_format(&png, image::ImageFormat::Png)
        .unwrap();
    let e = read_env(&png, u64::MAX).unwrap_err();
    assert!(
        matches!(e, Error::Io(IoError::Format { .. })) && message(&e).contains("a PNG file"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn a_loop_of_symbolic_links_is_not_a_missing_file() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = temp_dir("loop");
    let (a, b) = (dir.join("a.exr"), dir.join("b.exr"));
    std::os::unix::fs::symlink(&b, &a).unwrap();
    std::os::unix::fs::symlink(&a, &b).unwrap();
    let e = read_env(&a, u64::MAX).unwrap_err();
    assert!(matches!(e, Error::Io(IoError::Io { .. })), "{e}");
    assert!(message(&e).contains("a.exr"), "{e}");
    let e = read_env(&dir.join("missing.exr"), u64::MAX).unwrap_err();
    assert!(matches!(e, Error::Io(IoError::NotFound { .. })), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

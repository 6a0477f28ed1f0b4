//! Property tests of the core's input parsing and validation: whatever the
//! numbers or bytes, `Mesh::new`, `Mesh::load_obj`, `image_io::read_exr` and
//! `Camera::validate` return `Ok` or a descriptive `Err`, and never panic.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use facerelight_core::{image_io, Camera, Error, IoError, Mesh};
use proptest::collection::vec;
use proptest::prelude::*;

/// Cases per property: enough to reach the odd corners, small enough to keep
/// the suite quick.
const CASES: u32 = 512;
/// Largest deviation of a computed vertex normal from unit length.
const UNIT_TOLERANCE: f32 = 1e-4;
/// `Camera::validate`'s tolerance on RᵀR = I, and a margin either side of it
/// where this file's own arithmetic may round differently.
const ROTATION_TOLERANCE: f64 = 1e-4;
const ROTATION_MARGIN: f64 = 1e-3;
/// Edited EXR headers claiming more pixels than this get their original data
/// window back before reading: such a file aborts the process (see
/// `read_exr_refuses_a_huge_data_window`).
const MAX_EDITED_PIXELS: i64 = 1 << 22;

/// A unique path in the temporary directory for one generated file.
fn scratch(ext: &str) -> PathBuf {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!(
        "facerelight-props-{}-{n}.{ext}",
        std::process::id()
    ))
}

/// Writes `bytes` to a fresh file, runs `f` on it and removes the file.
fn with_file<T>(ext: &str, bytes: &[u8], f: impl FnOnce(&Path) -> T) -> T {
    let path = scratch(ext);
    std::fs::write(&path, bytes).expect("the temporary directory is writable");
    let out = f(&path);
    let _ = std::fs::remove_file(&path);
    out
}

// --- Strategies -------------------------------------------------------------

/// Floats of every kind: mostly ordinary, sometimes huge, tiny, zero,
/// infinite or NaN.
fn any_f32() -> impl Strategy<Value = f32> + Clone {
    prop_oneof![
        40 => -100.0_f32..100.0,
        2 => any::<f32>(),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(f32::MAX),
        1 => Just(f32::MIN_POSITIVE),
        1 => Just(0.0_f32),
    ]
}

fn any_f64() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![
        20 => -10.0_f64..10.0,
        2 => any::<f64>(),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(0.0_f64),
        1 => Just(1.0_f64),
    ]
}

/// Indices mostly below `n` (the vertex count), sometimes far past it.
fn index_below(n: usize) -> impl Strategy<Value = u32> + Clone {
    let n = u32::try_from(n.max(1)).unwrap_or(u32::MAX);
    prop_oneof![60 => 0..n, 1 => n..n.saturating_add(2), 1 => any::<u32>(), 1 => Just(u32::MAX)]
}

/// Either `n` rows (the right count) or any other count, of arbitrary values.
fn rows<T: std::fmt::Debug + Clone>(
    n: usize,
    row: impl Strategy<Value = T> + Clone,
) -> impl Strategy<Value = Option<Vec<T>>> {
    prop_oneof![
        2 => Just(None),
        3 => vec(row.clone(), n..=n).prop_map(Some),
        1 => vec(row, 0..8).prop_map(Some),
    ]
}

type MeshInput = (
    Vec<[f32; 3]>,
    Option<Vec<[f32; 3]>>,
    Option<Vec<[f32; 2]>>,
    Vec<[u32; 3]>,
);

fn mesh_input() -> impl Strategy<Value = MeshInput> {
    let finite = -100.0_f32..100.0;
    let positions = prop_oneof![
        vec([finite.clone(), finite.clone(), finite], 0..8),
        vec([any_f32(), any_f32(), any_f32()], 0..8),
    ];
    positions.prop_flat_map(|positions| {
        let n = positions.len();
        (
            Just(positions),
            rows(n, [any_f32(), any_f32(), any_f32()]),
            rows(n, [any_f32(), any_f32()]),
            vec([index_below(n), index_below(n), index_below(n)], 0..8),
        )
    })
}

/// One line of something that looks like an OBJ file, valid or not.
fn obj_line() -> impl Strategy<Value = String> {
    let number = prop_oneof![
        4 => (-100.0_f32..100.0).prop_map(|v| v.to_string()),
        1 => Just("nan".to_string()),
        1 => Just("inf".to_string()),
        1 => Just("-inf".to_string()),
        1 => Just("1e40".to_string()),
        1 => Just("x".to_string()),
        1 => Just(String::new()),
    ];
    let index = prop_oneof![
        4 => (1_i64..6).prop_map(|i| i.to_string()),
        1 => (-6_i64..=0).prop_map(|i| i.to_string()),
        1 => Just("4294967296".to_string()),
        1 => Just("99999999999999999999".to_string()),
        1 => Just("a".to_string()),
    ];
    let corner = prop_oneof![
        3 => index.clone(),
        1 => (index.clone(), index.clone()).prop_map(|(a, b)| format!("{a}/{b}")),
        1 => (index.clone(), index.clone()).prop_map(|(a, b)| format!("{a}//{b}")),
        1 => (index.clone(), index.clone(), index.clone())
            .prop_map(|(a, b, c)| format!("{a}/{b}/{c}")),
        1 => Just("/".to_string()),
        1 => Just("//".to_string()),
    ];
    prop_oneof![
        3 => vec(number.clone(), 0..5).prop_map(|v| format!("v {}", v.join(" "))),
        1 => vec(number.clone(), 0..4).prop_map(|v| format!("vn {}", v.join(" "))),
        1 => vec(number, 0..4).prop_map(|v| format!("vt {}", v.join(" "))),
        3 => vec(corner, 0..6).prop_map(|v| format!("f {}", v.join(" "))),
        1 => Just("o part".to_string()),
        1 => Just("g group".to_string()),
        1 => Just("s off".to_string()),
        1 => Just("mtllib missing.mtl".to_string()),
        1 => Just("usemtl nothing".to_string()),
        1 => Just("# comment".to_string()),
        1 => Just("l 1 2".to_string()),
        1 => Just("p 1".to_string()),
        1 => "[ -~]{0,20}",
    ]
}

/// A mostly well-formed OBJ file: finite vertices (with texture coordinates
/// and normals or without), polygons over them, and a few stray lines.
fn obj_text() -> impl Strategy<Value = String> {
    let vertex = [-100.0_f32..100.0, -100.0_f32..100.0, -100.0_f32..100.0];
    (vec(vertex, 3..8), any::<bool>(), any::<bool>()).prop_flat_map(|(verts, with_vt, with_vn)| {
        let n = verts.len() as i64;
        // 1-based indices, or relative ones counted back from the end.
        let index = prop_oneof![4 => 1..=n, 1 => -n..=-1_i64];
        let polygon = vec(index, 3..6).prop_map(move |corners| {
            let corner = |i: &i64| match (with_vt, with_vn) {
                (true, true) => format!("{i}/{i}/{i}"),
                (true, false) => format!("{i}/{i}"),
                (false, true) => format!("{i}//{i}"),
                (false, false) => i.to_string(),
            };
            let parts: Vec<String> = corners.iter().map(corner).collect();
            format!("f {}", parts.join(" "))
        });
        let body = (vec(polygon, 1..6), vec(obj_line(), 0..3)).prop_map(|(mut faces, junk)| {
            faces.extend(junk);
            faces
        });
        (Just(verts), body.prop_shuffle()).prop_map(move |(verts, body)| {
            let mut lines = Vec::new();
            for (i, v) in verts.iter().enumerate() {
                lines.push(format!("v {} {} {}", v[0], v[1], v[2]));
                if with_vt {
                    lines.push(format!("vt {} {}", v[0] / 100.0, v[1] / 100.0));
                }
                if with_vn {
                    lines.push(format!("vn 0 {} 1", i as f32 * 0.1));
                }
            }
            lines.extend(body);
            lines.join("\n")
        })
    })
}

/// Edits applied to a valid EXR file: overwrite a byte, cut the file short.
#[derive(Debug, Clone)]
enum Edit {
    Set(usize, u8),
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        6 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        1 => any::<usize>().prop_map(Edit::Truncate),
    ]
}

/// A small valid RGBA EXR written by the core itself.
fn valid_exr() -> Vec<u8> {
    let path = scratch("exr");
    let data: Vec<f32> = (0..3 * 2 * 4).map(|i| i as f32 * 0.125).collect();
    image_io::write_exr(&path, 3, 2, 4, &data).expect("writing a 3x2 EXR succeeds");
    let bytes = std::fs::read(&path).expect("the EXR just written is readable");
    let _ = std::fs::remove_file(&path);
    bytes
}

/// The `dataWindow` attribute of an EXR header: where its four `i32` start.
fn data_window_at(bytes: &[u8]) -> Option<usize> {
    let key = b"dataWindow\0box2i\0";
    let at = bytes.windows(key.len()).position(|w| w == key)?;
    // After the name and type: the attribute size (16), then xmin, ymin, xmax, ymax.
    let start = at + key.len() + 4;
    (start + 16 <= bytes.len()).then_some(start)
}

/// The pixel count the header's data window claims, when it can be found.
fn data_window_pixels(bytes: &[u8]) -> Option<i64> {
    let start = data_window_at(bytes)?;
    let v: Vec<i64> = bytes[start..start + 16]
        .chunks_exact(4)
        .map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
        .collect();
    // An inverted window (max < min) is read as a huge one too: count it by its extent.
    Some(((v[2] - v[0]).abs() + 1) * ((v[3] - v[1]).abs() + 1))
}

// --- Expectations ------------------------------------------------------------

fn finite<const N: usize>(rows: &[[f32; N]]) -> bool {
    rows.iter().flatten().all(|v| v.is_finite())
}

/// The arguments that are wrong in a `Mesh::new` call; an error must name one.
fn bad_mesh_args(input: &MeshInput) -> BTreeSet<&'static str> {
    let (positions, normals, uvs, indices) = input;
    let n = positions.len();
    let mut bad = BTreeSet::new();
    if n == 0 || !finite(positions) {
        bad.insert("positions");
    }
    if indices.is_empty() || indices.iter().flatten().any(|&i| i as usize >= n) {
        bad.insert("indices");
    }
    if let Some(normals) = normals {
        if normals.len() != n || !finite(normals) {
            bad.insert("normals");
        }
    }
    if let Some(uvs) = uvs {
        if uvs.len() != n || !finite(uvs) {
            bad.insert("uvs");
        }
    }
    bad
}

/// What a mesh that loaded or validated must satisfy.
fn check_valid_mesh(mesh: &Mesh) -> Result<(), TestCaseError> {
    let n = mesh.positions.len();
    prop_assert!(n > 0 && !mesh.indices.is_empty());
    prop_assert_eq!(mesh.normals.len(), n);
    prop_assert_eq!(mesh.uvs.len(), n);
    prop_assert!(mesh.indices.iter().flatten().all(|&i| (i as usize) < n));
    prop_assert!(finite(&mesh.positions) && finite(&mesh.normals) && finite(&mesh.uvs));
    Ok(())
}

fn is_format_error(e: &Error) -> bool {
    matches!(
        e,
        Error::Io(IoError::Format { .. }) | Error::Io(IoError::Io { .. })
    )
}

/// The problems `Camera::validate` must report, by argument name.
fn bad_camera_args(c: &Camera) -> BTreeSet<&'static str> {
    let mut bad = BTreeSet::new();
    let all = c.k.iter().flatten().chain(c.r.iter().flatten()).chain(&c.t);
    let all_finite = all.clone().all(|v| v.is_finite());
    if !all_finite || c.width == 0 || c.height == 0 {
        bad.insert("camera");
    }
    if !all_finite {
        return bad;
    }
    let k = &c.k;
    if k[0][0] <= 0.0
        || k[1][1] <= 0.0
        || k[1][0] != 0.0
        || k[2][0] != 0.0
        || k[2][1] != 0.0
        || (k[2][2] - 1.0).abs() > 1e-12
    {
        bad.insert("camera.K");
    }
    bad
}

/// max |RᵀR − I| and det R, in plain f64 arithmetic.
fn rotation_error(r: &[[f64; 3]; 3]) -> (f64, f64) {
    let mut err = 0.0_f64;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            err = err.max((dot - want).abs());
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    (err, det)
}

/// The rotation of a unit quaternion built from four numbers (not all zero).
fn rotation_from(q: [f64; 4]) -> [[f64; 3]; 3] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

fn plausible_camera() -> impl Strategy<Value = Camera> {
    (
        (10.0_f64..5000.0, 10.0_f64..5000.0, -5.0_f64..5.0),
        (0.0_f64..1000.0, 0.0_f64..1000.0),
        [-1.0_f64..1.0, -1.0_f64..1.0, -1.0_f64..1.0, 0.1_f64..1.0],
        [-1e3_f64..1e3, -1e3_f64..1e3, -1e3_f64..1e3],
        (1_u32..4096, 1_u32..4096),
    )
        .prop_map(|((fx, fy, s), (cx, cy), q, t, (width, height))| Camera {
            k: [[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]],
            r: rotation_from(q),
            t,
            width,
            height,
        })
}

fn arbitrary_camera() -> impl Strategy<Value = Camera> {
    let row3 = || [any_f64(), any_f64(), any_f64()];
    (
        [row3(), row3(), row3()],
        [row3(), row3(), row3()],
        row3(),
        prop_oneof![Just(0_u32), 1_u32..4096, any::<u32>()],
        prop_oneof![Just(0_u32), 1_u32..4096, any::<u32>()],
    )
        .prop_map(|(k, r, t, width, height)| Camera {
            k,
            r,
            t,
            width,
            height,
        })
}

/// A plausible camera with one of its 21 numbers or its size replaced.
fn perturbed_camera() -> impl Strategy<Value = Camera> {
    (plausible_camera(), 0_usize..23, any_f64()).prop_map(|(mut c, field, value)| {
        match field {
            0..=8 => c.k[field / 3][field % 3] = value,
            9..=17 => c.r[(field - 9) / 3][(field - 9) % 3] = value,
            18..=20 => c.t[field - 18] = value,
            21 => c.width = 0,
            _ => c.height = 0,
        }
        c
    })
}

fn check_camera(c: &Camera) -> Result<(), TestCaseError> {
    let bad = bad_camera_args(c);
    match c.validate() {
        Ok(()) => {
            prop_assert!(bad.is_empty(), "accepted a camera with bad {bad:?}: {c:?}");
            let (err, det) = rotation_error(&c.r);
            prop_assert!(
                err <= ROTATION_TOLERANCE * (1.0 + ROTATION_MARGIN) && det > 0.0,
                "accepted R with |RᵀR - I| = {err:e}, det = {det}: {c:?}"
            );
        }
        Err(e) => {
            prop_assert!(!e.message.is_empty());
            if e.arg == "camera.R" {
                let (err, det) = rotation_error(&c.r);
                prop_assert!(
                    bad.is_empty()
                        && (err >= ROTATION_TOLERANCE * (1.0 - ROTATION_MARGIN) || det <= 0.0),
                    "rejected R with |RᵀR - I| = {err:e}, det = {det}, other problems {bad:?}"
                );
            } else {
                prop_assert!(
                    bad.contains(e.arg.as_str()),
                    "error names {:?} but the bad arguments are {bad:?}: {c:?}",
                    e.arg
                );
            }
        }
    }
    Ok(())
}

// --- Properties --------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn mesh_new_names_the_bad_argument(input in mesh_input()) {
        let bad = bad_mesh_args(&input);
        let computed_normals = input.1.is_none();
        let (positions, normals, uvs, indices) = input;
        match Mesh::new(positions, normals, uvs, indices) {
            Ok(mesh) => {
                prop_assert!(bad.is_empty(), "accepted a mesh with bad {bad:?}");
                check_valid_mesh(&mesh)?;
                prop_assert!(mesh.validate().is_ok());
                if computed_normals {
                    for n in &mesh.normals {
                        let len = n.iter().map(|v| v * v).sum::<f32>().sqrt();
                        prop_assert!((len - 1.0).abs() < UNIT_TOLERANCE, "normal {n:?}");
                    }
                }
            }
            Err(e) => {
                prop_assert!(
                    bad.contains(e.arg.as_str()),
                    "error names {:?} ({}) but the bad arguments are {bad:?}",
                    e.arg,
                    e.message
                );
                prop_assert!(!e.message.is_empty());
            }
        }
    }

    #[test]
    fn load_obj_survives_arbitrary_bytes(bytes in vec(any::<u8>(), 0..512)) {
        match with_file("obj", &bytes, Mesh::load_obj) {
            Ok(mesh) => check_valid_mesh(&mesh)?,
            Err(e) => prop_assert!(is_format_error(&e), "unexpected error kind: {e}"),
        }
    }

    #[test]
    fn load_obj_survives_obj_like_text(lines in vec(obj_line(), 0..24)) {
        let text = lines.join("\n");
        match with_file("obj", text.as_bytes(), Mesh::load_obj) {
            Ok(mesh) => check_valid_mesh(&mesh)?,
            Err(e) => prop_assert!(is_format_error(&e), "unexpected error kind: {e}"),
        }
    }

    #[test]
    fn load_obj_survives_near_valid_files(text in obj_text()) {
        match with_file("obj", text.as_bytes(), Mesh::load_obj) {
            Ok(mesh) => check_valid_mesh(&mesh)?,
            Err(e) => prop_assert!(is_format_error(&e), "unexpected error kind: {e}"),
        }
    }

    #[test]
    fn read_exr_survives_arbitrary_bytes(bytes in vec(any::<u8>(), 0..1024)) {
        if let Ok((w, h, data)) = with_file("exr", &bytes, image_io::read_exr) {
            prop_assert_eq!(data.len(), w as usize * h as usize * 4);
        }
    }

    #[test]
    fn read_exr_survives_edited_files(edits in vec(edit(), 1..6)) {
        let original = valid_exr();
        let mut bytes = original.clone();
        for e in &edits {
            match *e {
                Edit::Set(i, b) => {
                    let at = i % bytes.len().max(1);
                    if let Some(slot) = bytes.get_mut(at) {
                        *slot = b;
                    }
                }
                Edit::Truncate(n) => {
                    let len = n % (bytes.len() + 1);
                    bytes.truncate(len);
                }
            }
        }
        // A data window of billions of pixels aborts the process (see
        // `read_exr_refuses_a_huge_data_window`): such edits of the window are
        // undone here and left to that test; the other edits still apply.
        if let Some(start) = data_window_at(&bytes) {
            let huge = data_window_pixels(&bytes).is_some_and(|n| n > MAX_EDITED_PIXELS);
            if huge && start + 16 <= original.len() {
                bytes[start..start + 16].copy_from_slice(&original[start..start + 16]);
            }
        }
        match with_file("exr", &bytes, image_io::read_exr) {
            Ok((w, h, data)) => prop_assert_eq!(data.len(), w as usize * h as usize * 4),
            Err(e) => prop_assert!(is_format_error(&e), "unexpected error kind: {e}"),
        }
    }

    #[test]
    fn camera_validate_survives_arbitrary_numbers(c in arbitrary_camera()) {
        check_camera(&c)?;
    }

    #[test]
    fn camera_validate_names_a_single_bad_number(c in perturbed_camera()) {
        check_camera(&c)?;
    }

    #[test]
    fn camera_validate_accepts_plausible_cameras(c in plausible_camera()) {
        prop_assert!(c.validate().is_ok(), "{c:?}");
    }
}

#[test]
fn valid_exr_reads_back() {
    let bytes = valid_exr();
    let (w, h, data) = with_file("exr", &bytes, image_io::read_exr).expect("a valid EXR reads");
    assert_eq!((w, h), (3, 2));
    assert_eq!(data.len(), 24);
    assert_eq!(data[5], 0.625);
}

/// Two bytes edited in a valid (tiled) file: the `chunkCount` attribute's
/// name is spoilt, so the reader no longer checks the chunk count, and the
/// data window's xmin becomes -855,638,016, so the header claims
/// 855,638,019 x 2 pixels. `read_exr` allocates the whole RGBA buffer
/// (27 GB) unless the header's size is checked first; it must be refused
/// with a format error. Found by `read_exr_survives_edited_files`.
#[test]
fn read_exr_refuses_a_huge_data_window() {
    let mut bytes = valid_exr();
    let key = b"chunkCount\0";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("the core writes a chunkCount attribute");
    bytes[at + 6] = 0xf0;
    let start = data_window_at(&bytes).expect("a valid EXR has a data window");
    bytes[start..start + 4].copy_from_slice(&(-855_638_016_i32).to_le_bytes());
    assert_eq!(data_window_pixels(&bytes), Some(855_638_019 * 2));
    let result = with_file("exr", &bytes, image_io::read_exr);
    assert!(result.is_err_and(|e| is_format_error(&e)));
}

//! The paper's frame-rate table (section 6) at 512×512 RGBA8, each scene
//! without and with readback. Criterion's "thrpt" line is frames/s.
//!
//! Meshes: `simple` (the sample face simplified to ~1,150 triangles, the
//! paper's simple model), `scanner` (the sample face, 12,228 triangles) and
//! `large` (the 106,111-triangle template head of the shared data, read
//! from `FACERELIGHT_TEMPLATE` or `../shared/data/template/template.ply`
//! beside the checkout; skipped when absent). Scenes: 1 light; 8 lights +
//! over-exposure (2 doubling passes); the same with a 1024² shadow map per
//! light and the eye highlights, lights static; the same with every light
//! moving every frame. The lights and material are those of
//! `benches/frame_table.py`, which times the same table against an OpenGL
//! peer; the planner picks forward or deferred lighting as it does for users.
//! As in the paper's engine, the frame buffer and the detail texture are
//! 8-bit (`TargetFormat::Rgba8`, `DetailFormat::Rgba8`); the row
//! "1L, half detail" is the first scene with the default half-float detail
//! texture instead, for the ratio.
//!
//! Each scene is timed waiting for every frame (no readback, float32
//! readback, native readback), and streamed: frame n + 1 is submitted
//! before frame n is waited for or read back (`FrameOptions::read_back`
//! queues frames), as `Renderer.stream` reads frames in Python.
//!
//! The rows "8L+OE, lobe Phong" and "8L+OE, lobe GGX" time the second
//! scene (waited for, no readback) with the paper's Phong specular and with
//! the GGX microfacet lobe (alpha 0.2, skin's f0) in the same run, for
//! the cost of the lobe; the doubling passes are the scene's two in both.
//!
//! All rows above draw every frame whole (`reuse_lights: false`), as they
//! were always timed. The rows "8L+OE+shadows+eyes, one moving" and the
//! same ", kept" move one light of the eight each frame: drawn whole, then
//! with the seven others kept as their summed light (frame coherence), and
//! with the doubling passes left to the planner (none).
//!
//! `cargo bench --bench frame_rate -- scanner` runs one mesh's rows;
//! `-- 'scanner.*lobe'` the two lobe rows.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use facerelight_core::render::{DetailTexture, CORNEA_RADIUS_MM};
use facerelight_core::simplify::{simplify, SimplifyOptions};
use facerelight_core::{
    AdapterChoice, Camera, DetailFormat, Face, FrameOptions, GpuContext, Light, Material, Mesh,
    Renderer, Scene, SpecularModel, TargetFormat,
};

const SIZE: u32 = 512;
const SIMPLE_TRIANGLES: usize = 1150;
/// Section 5: the hemispheres' centres sit this far behind the eye
/// landmarks' centres (the cornea's radius less a 2 mm apex offset).
const EYE_CENTRE_DEPTH_MM: f32 = CORNEA_RADIUS_MM - 2.0;
/// The centres of the sample face's eye contours (`data/james/james.ljson`).
const EYE_LANDMARKS: [[f32; 3]; 2] = [
    [-46.303_64, 10.534_839, 5.594_603],
    [19.813_33, 9.510_33, -1.475_555],
];
/// Eight lights of this power peak at 8 × 0.45 × (0.55 + 0.15) = 2.5 > 2:
/// the over-exposure two doubling passes undo.
const POWER_ONE_LIGHT: f32 = 1.0;
const POWER_EIGHT_LIGHTS: f32 = 0.45;
const LIGHT_DISTANCE_RADII: f32 = 4.0;
const MOVE_FRACTION: f32 = 0.01;
const MOVE_STEP_RAD: f32 = 0.1;

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../python/facerelight/data")
}

fn sample_face() -> Mesh {
    Mesh::load_obj(&data_dir().join("james/james.obj"))
        .expect("the sample face ships in python/facerelight/data")
}

/// The camera of the sample capture (data/james_flash/camera.json).
fn photo_camera() -> Camera {
    let f = 3_660.970_561_718_253_5;
    Camera {
        k: [[f, 0.0, 255.5], [0.0, f, 255.5], [0.0, 0.0, 1.0]],
        r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        t: [24.106_243, -10.721_435_5, 2_478.413_048],
        width: SIZE,
        height: SIZE,
    }
}

/// Looking down −z at the mesh from six bounding radii, the mesh filling
/// the image with a 10 % margin (as `facerelight.bench.frontal_camera`).
fn frontal_camera(mesh: &Mesh) -> Camera {
    let b = mesh.bounds();
    let (c, radius) = (b.centre(), b.radius());
    let f = f64::from(SIZE) / 2.0 * 6.0 / 1.1;
    let half = f64::from(SIZE) / 2.0 - 0.5;
    let eye = [c.x, c.y, c.z + 6.0 * radius].map(f64::from);
    Camera {
        k: [[f, 0.0, half], [0.0, f, half], [0.0, 0.0, 1.0]],
        r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        t: [-eye[0], eye[1], eye[2]],
        width: SIZE,
        height: SIZE,
    }
}

/// A binary little-endian PLY with float x, y, z first in each vertex and
/// faces as a uchar count and int indices (the template head's layout).
fn read_ply(path: &Path) -> Result<Mesh, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let end = b"end_header\n";
    let header_len = bytes
        .windows(end.len())
        .position(|w| w == end)
        .ok_or("no end_header")?
        + end.len();
    let header = std::str::from_utf8(&bytes[..header_len]).map_err(|e| e.to_string())?;
    if !header.contains("format binary_little_endian 1.0") {
        return Err("only binary little-endian PLY".into());
    }
    let (mut vertices, mut faces, mut stride, mut in_vertex) = (0usize, 0usize, 0usize, false);
    for line in header.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["element", "vertex", n] => {
                vertices = n.parse().map_err(|_| "bad vertex count")?;
                in_vertex = true;
            }
            ["element", "face", n] => {
                faces = n.parse().map_err(|_| "bad face count")?;
                in_vertex = false;
            }
            ["property", ty, _] if in_vertex => {
                stride += match *ty {
                    "float" | "int" | "uint" | "float32" => 4,
                    "uchar" | "char" | "uint8" => 1,
                    "short" | "ushort" => 2,
                    "double" => 8,
                    other => return Err(format!("vertex property type {other}")),
                }
            }
            _ => {}
        }
    }
    let f32_at =
        |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    let mut at = header_len;
    let mut positions = Vec::with_capacity(vertices);
    for _ in 0..vertices {
        positions.push([f32_at(at), f32_at(at + 4), f32_at(at + 8)]);
        at += stride;
    }
    let mut indices = Vec::with_capacity(faces);
    for _ in 0..faces {
        let n = usize::from(bytes[at]);
        if n != 3 {
            return Err(format!("face with {n} vertices"));
        }
        let idx = |k: usize| {
            let o = at + 1 + 4 * k;
            u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]])
        };
        indices.push([idx(0), idx(1), idx(2)]);
        at += 13;
    }
    Mesh::new(positions, None, None, indices).map_err(|e| e.to_string())
}

fn template_path() -> PathBuf {
    std::env::var_os("FACERELIGHT_TEMPLATE").map_or_else(
        || {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../../shared/data/template/template.ply")
        },
        PathBuf::from,
    )
}

/// The sample face's texture in linear RGB, uploaded in each format: a
/// detail texture of realistic size (ones on the large mesh, whose uvs are
/// all zero).
fn details<const N: usize>(
    renderer: &Renderer,
    ones: bool,
    formats: [DetailFormat; N],
) -> [DetailTexture; N] {
    let img = image::open(data_dir().join("james/james.jpg"))
        .expect("the sample texture")
        .to_rgb32f();
    let (w, h) = img.dimensions();
    let rgb: Vec<f32> = if ones {
        vec![1.0; (w * h * 3) as usize]
    } else {
        img.into_raw()
            .into_iter()
            .map(facerelight_core::image_io::srgb_to_linear)
            .collect()
    };
    formats.map(|format| {
        renderer
            .upload_detail_as(w, h, &rgb, format)
            .expect("detail upload")
    })
}

/// `n` warm-white point lights on a cone in front of the mesh, as
/// `facerelight.bench.ring_of_lights`; `frame` moves them when `moving`.
fn ring_of_lights(mesh: &Mesh, n: usize, shadows: bool, frame: u64, moving: bool) -> Vec<Light> {
    let b = mesh.bounds();
    let (c, distance) = (b.centre(), LIGHT_DISTANCE_RADII * b.radius());
    let power = if n == 1 {
        POWER_ONE_LIGHT
    } else {
        POWER_EIGHT_LIGHTS
    };
    let a = frame as f32 * MOVE_STEP_RAD;
    let shift = if moving {
        [a.sin(), a.cos()].map(|v| v * MOVE_FRACTION * distance)
    } else {
        [0.0, 0.0]
    };
    (0..n)
        .map(|i| {
            let angle = std::f32::consts::TAU * i as f32 / n as f32;
            let mut light = Light::point(
                [
                    c.x + 0.6 * angle.cos() * distance + shift[0],
                    c.y + 0.35 * angle.sin() * distance + shift[1],
                    c.z + 0.85 * distance,
                ],
                [power, 0.95 * power, 0.9 * power],
            );
            light.casts_shadow = shadows;
            light
        })
        .collect()
}

struct SceneCase {
    name: &'static str,
    lights: usize,
    doubling: u32,
    shadows_and_eyes: bool,
    moving: bool,
}

impl SceneCase {
    /// The scene's lights at `frame` on `mesh`.
    fn scene(&self, mesh: &Mesh, frame: u64, material: Material) -> Scene {
        Scene {
            lights: ring_of_lights(mesh, self.lights, self.shadows_and_eyes, frame, self.moving),
            ambient: [0.02; 3],
            sh_ambient: None,
            material,
        }
    }
}

const SCENES: [SceneCase; 4] = [
    SceneCase {
        name: "1L",
        lights: 1,
        doubling: 0,
        shadows_and_eyes: false,
        moving: false,
    },
    SceneCase {
        name: "8L+OE",
        lights: 8,
        doubling: 2,
        shadows_and_eyes: false,
        moving: false,
    },
    SceneCase {
        name: "8L+OE+shadows+eyes static",
        lights: 8,
        doubling: 2,
        shadows_and_eyes: true,
        moving: false,
    },
    SceneCase {
        name: "8L+OE+shadows+eyes moving",
        lights: 8,
        doubling: 2,
        shadows_and_eyes: true,
        moving: true,
    },
];

fn bench(c: &mut Criterion) {
    let ctx = match GpuContext::new(AdapterChoice::from_env().unwrap_or_default()) {
        Ok(ctx) => Arc::new(ctx),
        Err(e) => {
            eprintln!("no GPU adapter, nothing to measure: {e}");
            return;
        }
    };
    eprintln!("adapter: {:?}", ctx.summary);
    let material = Material {
        ambient: [0.55, 0.4, 0.32],
        diffuse: [0.55, 0.4, 0.32],
        specular: [0.15; 3],
        shininess: 6.0,
        ..Material::default()
    };
    let face = sample_face();
    let simple = simplify(&face, SIMPLE_TRIANGLES, &SimplifyOptions::default())
        .expect("simplify")
        .mesh;
    let mut meshes = vec![
        ("simple", simple, photo_camera(), true),
        ("scanner", face, photo_camera(), true),
    ];
    match read_ply(&template_path()) {
        Ok(large) => {
            let camera = frontal_camera(&large);
            meshes.push(("large", large, camera, false));
        }
        Err(e) => eprintln!("large: skipped ({e})"),
    }
    for (mesh_name, mesh, camera, textured) in &meshes {
        let mut renderer =
            Renderer::new(Arc::clone(&ctx), SIZE, SIZE, TargetFormat::Rgba8).expect("renderer");
        let gpu_mesh = renderer.upload_mesh(mesh).expect("upload");
        let [detail, half_detail] = details(
            &renderer,
            !textured,
            [DetailFormat::Rgba8, DetailFormat::Rgba16Float],
        );
        let eyes = textured.then(|| {
            let mean = [0, 1, 2].map(|k| (EYE_LANDMARKS[0][k] + EYE_LANDMARKS[1][k]) / 2.0);
            let eye = camera.centre();
            let mut forward = [0, 1, 2].map(|k| eye[k] as f32 - mean[k]);
            let len = forward.iter().map(|v| v * v).sum::<f32>().sqrt();
            forward = forward.map(|v| v / len);
            let centres =
                EYE_LANDMARKS.map(|p| [0, 1, 2].map(|k| p[k] - forward[k] * EYE_CENTRE_DEPTH_MM));
            renderer
                .upload_eyes(&centres, forward, CORNEA_RADIUS_MM)
                .expect("eyes")
        });
        let face = Face {
            mesh: &gpu_mesh,
            detail: Some(&detail),
            eyes: eyes.as_ref(),
        };
        let mut group = c.benchmark_group(format!(
            "frame_rate_{SIZE}px/{mesh_name}_{}tris",
            mesh.triangle_count()
        ));
        group.throughput(Throughput::Elements(1));
        for case in &SCENES {
            // Each frame drawn anew, as these rows always timed it (the
            // rows "kept" below time frame coherence).
            let options = FrameOptions {
                doubling_passes: Some(case.doubling),
                shadows: case.shadows_and_eyes,
                eyes: case.shadows_and_eyes,
                reuse_lights: false,
                ..Default::default()
            };
            for (readback, stream) in Readback::ALL
                .into_iter()
                .flat_map(|r| [(r, false), (r, true)])
            {
                let options = FrameOptions {
                    read_back: readback != Readback::None,
                    ..options
                };
                let mut frame = 0u64;
                let mut draw = |renderer: &mut Renderer| {
                    frame += 1;
                    let scene = case.scene(mesh, frame, material);
                    renderer
                        .render(&face, camera, &scene, &options)
                        .expect("render");
                };
                let id = format!(
                    "{}{}{}",
                    case.name,
                    if stream { ", stream" } else { "" },
                    readback.suffix()
                );
                group.bench_function(id, |b| {
                    // Streamed: one frame in flight ahead of the one waited
                    // for or read (frame n + 1 draws while frame n is read).
                    if stream {
                        draw(&mut renderer);
                    }
                    b.iter(|| {
                        draw(&mut renderer);
                        match (readback, stream) {
                            (Readback::None, false) => renderer.finish().expect("finish"),
                            (Readback::None, true) => renderer.finish_previous().expect("finish"),
                            (Readback::Float, _) => {
                                renderer.read_back().map(drop).expect("readback")
                            }
                            (Readback::Native, _) => {
                                renderer.read_back_native().map(drop).expect("readback")
                            }
                        }
                    });
                    renderer.drop_queued_readbacks();
                    renderer.finish().expect("finish");
                });
            }
        }
        let case = &SCENES[0];
        let mut frame = 0u64;
        group.bench_function(format!("{}, half detail", case.name), |b| {
            b.iter(|| {
                frame += 1;
                let scene = case.scene(mesh, frame, material);
                renderer
                    .render(
                        &Face {
                            detail: Some(&half_detail),
                            ..face
                        },
                        camera,
                        &scene,
                        &FrameOptions {
                            reuse_lights: false,
                            ..Default::default()
                        },
                    )
                    .expect("render");
                renderer.finish().expect("finish");
            })
        });
        let case = &SCENES[1];
        for (label, specular_model) in
            [("Phong", SpecularModel::Phong), ("GGX", SpecularModel::Ggx)]
        {
            let material = Material {
                specular_model,
                // The GGX width fitted to the bundled capture's skin.
                roughness: 0.2,
                ..material
            };
            let options = FrameOptions {
                doubling_passes: Some(case.doubling),
                reuse_lights: false,
                ..Default::default()
            };
            let mut frame = 0u64;
            group.bench_function(format!("{}, lobe {label}", case.name), |b| {
                b.iter(|| {
                    frame += 1;
                    let scene = case.scene(mesh, frame, material);
                    renderer
                        .render(&face, camera, &scene, &options)
                        .expect("render");
                    renderer.finish().expect("finish");
                })
            });
        }
        // Frame coherence: one light of eight shadowed lights moving each
        // frame, the others kept as their summed light (`reuse_lights`),
        // against the same frames drawn whole; and the doubling passes left
        // to the planner (none: light x detail clamps once, at the write).
        let case = &SCENES[2];
        for reuse in [false, true] {
            let options = FrameOptions {
                shadows: true,
                eyes: true,
                reuse_lights: reuse,
                ..Default::default()
            };
            let mut frame = 0u64;
            let id = format!(
                "8L+OE+shadows+eyes, one moving{}",
                if reuse { ", kept" } else { "" }
            );
            group.bench_function(id, |b| {
                b.iter(|| {
                    frame += 1;
                    let mut scene = case.scene(mesh, frame, material);
                    let moved = ring_of_lights(mesh, case.lights, true, frame, true);
                    scene.lights[0] = moved[0];
                    renderer
                        .render(&face, camera, &scene, &options)
                        .expect("render");
                    renderer.finish().expect("finish");
                })
            });
        }
        group.finish();
    }
}

/// What each frame brings back to the CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Readback {
    /// Nothing: the frame is waited for.
    None,
    /// RGBA float32, as the Python API returns by default.
    Float,
    /// The target's own bytes, unconverted.
    Native,
}

impl Readback {
    const ALL: [Readback; 3] = [Readback::None, Readback::Float, Readback::Native];

    fn suffix(self) -> &'static str {
        match self {
            Readback::None => "",
            Readback::Float => ", readback",
            Readback::Native => ", readback native",
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(std::time::Duration::from_secs(1))
        .measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);

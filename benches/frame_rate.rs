//! Frames per second of the renderer at 512×512 on the sample face
//! (12,228 triangles): 1 light, and 8 lights + 2 doubling passes, each
//! without and with readback. Criterion's "thrpt" line is frames/s.

use std::path::PathBuf;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use facerelight_core::{
    AdapterChoice, Camera, FrameOptions, GpuContext, Light, Material, Mesh, Renderer, Scene,
    TargetFormat,
};

const SIZE: u32 = 512;

fn sample_face() -> Mesh {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../python/facerelight/data/james/james.obj");
    Mesh::load_obj(&path).expect("the sample face ships in python/facerelight/data")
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

fn lights(n: usize) -> Vec<Light> {
    (0..n)
        .map(|i| {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            Light::point(
                [1500.0 * a.cos(), 800.0 * a.sin(), 2200.0],
                [0.6, 0.55, 0.5],
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let ctx = match GpuContext::new(AdapterChoice::from_env().unwrap_or_default()) {
        Ok(ctx) => Arc::new(ctx),
        Err(e) => {
            eprintln!("no GPU adapter, nothing to measure: {e}");
            return;
        }
    };
    eprintln!("adapter: {:?}", ctx.summary);
    let mut renderer =
        Renderer::new(Arc::clone(&ctx), SIZE, SIZE, TargetFormat::Rgba8).expect("renderer");
    let face = sample_face();
    let mesh = renderer.upload_mesh(&face).expect("upload");
    let camera = photo_camera();
    let material = Material {
        ambient: [0.55, 0.4, 0.32],
        diffuse: [0.55, 0.4, 0.32],
        specular: [0.15; 3],
        shininess: 6.0,
    };
    let cases = [("1 light", 1, 0), ("8 lights + 2 doubling", 8, 2)];
    let mut group = c.benchmark_group(format!("frame_rate_{SIZE}px_{}tris", face.triangle_count()));
    group.throughput(Throughput::Elements(1));
    for (name, n_lights, doubling) in cases {
        let scene = Scene {
            lights: lights(n_lights),
            ambient: [0.02; 3],
            material,
        };
        let options = FrameOptions {
            doubling_passes: Some(doubling),
            ..Default::default()
        };
        group.bench_function(format!("{name}, no readback"), |b| {
            b.iter(|| {
                renderer
                    .render(&mesh, None, &camera, &scene, &options)
                    .expect("render");
                renderer.finish().expect("finish")
            })
        });
        group.bench_function(format!("{name}, readback"), |b| {
            b.iter(|| {
                renderer
                    .render(&mesh, None, &camera, &scene, &options)
                    .expect("render");
                renderer.read_back().expect("readback")
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = bench
}
criterion_main!(benches);

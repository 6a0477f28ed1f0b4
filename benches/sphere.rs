//! Gaussian-sphere reflectance map: clustering + fill at 1°, 2° and 5° from 60k samples
//! over a face-like cap of normals, and sampling the map at 250k G-buffer normals.
//!
//! Run with `cargo bench -p facerelight-bench --bench sphere`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use facerelight_core::sphere::{cluster, fill, SphereGrid};

/// Skin pixels of a 512×512 flash photo of a face, roughly.
const SAMPLES: usize = 60_000;
/// Pixels of a 512×512 G-buffer.
const GBUFFER_NORMALS: usize = 250_000;
/// Face normals reach about this far from the camera axis before the silhouette.
const CAP_HALF_ANGLE_DEG: f32 = 80.0;
/// Fraction of the samples that are outliers (hair, eyebrows, model errors).
const OUTLIER_FRACTION: f32 = 0.03;

/// SplitMix64, so that the bench needs no extra crate.
struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Random normals over the front cap, uniform in solid angle, with few upward normals
/// (hair covers the forehead top) — the typical coverage of a face.
fn face_normals(rng: &mut Rng, count: usize) -> Vec<[f32; 3]> {
    let cos_cap = CAP_HALF_ANGLE_DEG.to_radians().cos();
    let mut normals = Vec::with_capacity(count);
    while normals.len() < count {
        let cos_theta = 1.0 - rng.unit() * (1.0 - cos_cap);
        let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        let phi = rng.unit() * std::f32::consts::TAU;
        let n = [sin_theta * phi.cos(), sin_theta * phi.sin(), -cos_theta];
        // n.y < 0 is up; keep one upward normal in five beyond 35° of elevation.
        let up = (-n[1]).asin().to_degrees();
        if up > 35.0 && rng.unit() > 0.2 {
            continue;
        }
        normals.push(n);
    }
    normals
}

/// Flash-lit skin: diffuse plus a highlight around the view direction, a little noise
/// and some outliers.
fn flash_colors(rng: &mut Rng, normals: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let albedo = [0.7f32, 0.45, 0.35];
    normals
        .iter()
        .map(|n| {
            let cos = (-n[2]).max(0.0);
            let specular = 0.3 * cos.powi(60);
            if rng.unit() < OUTLIER_FRACTION {
                let dark = 0.05 * rng.unit();
                [dark, dark, dark]
            } else {
                albedo.map(|a| a * cos + specular + 0.02 * (rng.unit() - 0.5))
            }
        })
        .collect()
}

fn cluster_and_fill(c: &mut Criterion) {
    let mut rng = Rng(2003);
    let normals = face_normals(&mut rng, SAMPLES);
    let colors = flash_colors(&mut rng, &normals);

    let mut group = c.benchmark_group("sphere");
    group.sample_size(20);
    for res_deg in [1.0f32, 2.0, 5.0] {
        let Ok(grid) = SphereGrid::new(res_deg) else {
            continue;
        };
        let label = format!("{res_deg}deg");
        group.bench_with_input(BenchmarkId::new("cluster", &label), &grid, |b, grid| {
            b.iter(|| {
                cluster(grid, black_box(&normals), black_box(&colors)).map(|c| c.n_with_data())
            })
        });
        let Ok(clusters) = cluster(&grid, &normals, &colors) else {
            continue;
        };
        group.bench_with_input(BenchmarkId::new("fill", &label), &grid, |b, grid| {
            b.iter(|| fill(grid, black_box(&clusters)).map(|m| m.rgb().len()))
        });
        group.bench_with_input(
            BenchmarkId::new("cluster_fill", &label),
            &grid,
            |b, grid| {
                b.iter(|| {
                    cluster(grid, black_box(&normals), black_box(&colors))
                        .and_then(|clusters| fill(grid, &clusters))
                        .map(|m| m.rgb().len())
                })
            },
        );
    }

    let grid = SphereGrid::default();
    if let Ok(map) = cluster(&grid, &normals, &colors).and_then(|clusters| fill(&grid, &clusters)) {
        let gbuffer = face_normals(&mut rng, GBUFFER_NORMALS);
        group.bench_function("sample_many/1deg/250k", |b| {
            b.iter(|| map.sample_many(black_box(&gbuffer)).len())
        });
    }
    group.finish();
}

criterion_group!(benches, cluster_and_fill);
criterion_main!(benches);

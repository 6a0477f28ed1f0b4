//! Environment lights: median cut and the spherical-harmonic remainder
//! against analytic environments.

#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

use std::f64::consts::PI;

use facerelight_core::env::{extract_lights, sh_irradiance, EnvMap};

fn direction(w: usize, h: usize, u: usize, v: usize) -> [f64; 3] {
    let phi = 2.0 * PI * (u as f64 + 0.5) / w as f64 - PI;
    let theta = PI / 2.0 - PI * (v as f64 + 0.5) / h as f64;
    [
        theta.cos() * phi.sin(),
        theta.sin(),
        theta.cos() * phi.cos(),
    ]
}

fn pixel_solid_angle(w: usize, h: usize, v: usize) -> f64 {
    let top = PI / 2.0 - PI * v as f64 / h as f64;
    let bottom = PI / 2.0 - PI * (v + 1) as f64 / h as f64;
    (top.sin() - bottom.sin()) * 2.0 * PI / w as f64
}

/// A map of `background` with a disc of `radiance` and angular radius
/// `radius_deg` around `centre`; returns it and the disc's power per channel.
fn disc_map(
    w: usize,
    centre: [f64; 3],
    radius_deg: f64,
    radiance: [f32; 3],
    background: f32,
) -> (EnvMap, [f64; 3]) {
    let h = w / 2;
    let cos_r = radius_deg.to_radians().cos();
    let mut data = vec![background; w * h * 3];
    let mut power = [0.0; 3];
    for v in 0..h {
        for u in 0..w {
            let d = direction(w, h, u, v);
            if d[0] * centre[0] + d[1] * centre[1] + d[2] * centre[2] >= cos_r {
                let i = (v * w + u) * 3;
                data[i..i + 3].copy_from_slice(&radiance);
                for c in 0..3 {
                    power[c] += f64::from(radiance[c]) * pixel_solid_angle(w, h, v);
                }
            }
        }
    }
    (EnvMap::new("env", w as u32, h as u32, data).unwrap(), power)
}

fn normalise(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
    let d: f64 = (0..3).map(|k| f64::from(a[k]) * b[k]).sum();
    d.clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn a_small_disc_is_one_light_in_its_direction_with_its_power() {
    // 2048 wide: the median cut runs on 2 x 2 blocks.
    for width in [1024, 2048] {
        let centre = normalise([0.6, 0.3, -0.5]);
        let (env, power) = disc_map(width, centre, 3.0, [40.0, 30.0, 20.0], 0.0);
        let out = extract_lights(&env, 8, 0.0, 1.0).unwrap();
        assert_eq!(out.lights.len(), 1, "{:?}", out.lights);
        let light = out.lights[0];
        assert!(angle_deg(light.direction, centre) < 0.5);
        for c in 0..3 {
            let rel = (f64::from(light.rgb[c]) - power[c]).abs() / power[c];
            assert!(rel < 0.01, "channel {c}: {} vs {}", light.rgb[c], power[c]);
        }
        let peak = out.sh.iter().flatten().fold(0.0_f32, |m, v| m.max(v.abs()));
        assert!(peak < 0.01 * power[0] as f32, "{:?}", out.sh);
    }
}

#[test]
fn rotation_turns_the_light_about_y_and_scale_scales() {
    let centre = normalise([0.0, 0.2, 1.0]);
    let (env, _) = disc_map(512, centre, 4.0, [10.0; 3], 0.01);
    let a = extract_lights(&env, 1, 0.0, 1.0).unwrap();
    let b = extract_lights(&env, 1, 90.0, 2.0).unwrap();
    // +z turned 90 degrees towards +x.
    let turned = [centre[2], centre[1], -centre[0]];
    assert!(
        angle_deg(b.lights[0].direction, turned) < 0.5,
        "{:?}",
        b.lights
    );
    assert!((b.lights[0].rgb[0] / a.lights[0].rgb[0] - 2.0).abs() < 1e-3);
}

#[test]
fn lights_and_harmonics_carry_the_irradiance_and_power() {
    let (env, _) = disc_map(512, normalise([-0.5, 0.5, 0.7]), 8.0, [5.0, 4.0, 3.0], 0.2);
    let (w, h) = (512, 256);
    let out = extract_lights(&env, 4, 0.0, 1.0).unwrap();
    // Power: the harmonics' band 0 times 4π Y0 over π, plus the lights.
    let mut total = [0.0; 3];
    for v in 0..h {
        for u in 0..w {
            for c in 0..3 {
                total[c] += f64::from(env.data[(v * w + u) * 3 + c]) * pixel_solid_angle(w, h, v);
            }
        }
    }
    for c in 0..3 {
        let carried = f64::from(out.sh[0][c]) * 4.0 * 0.282_094_792
            + out.lights.iter().map(|l| f64::from(l.rgb[c])).sum::<f64>();
        assert!(
            (carried / total[c] - 1.0).abs() < 0.01,
            "{carried} vs {}",
            total[c]
        );
    }
    // Irradiance at a few normals: brute force against lights + harmonics.
    for n in [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        normalise([-0.5, 0.5, 0.7]),
        [0.0, 0.0, -1.0],
    ] {
        let mut e = 0.0;
        for v in 0..h {
            for u in 0..w {
                let d = direction(w, h, u, v);
                let c = (d[0] * n[0] + d[1] * n[1] + d[2] * n[2]).max(0.0);
                e += f64::from(env.data[(v * w + u) * 3]) * c * pixel_solid_angle(w, h, v);
            }
        }
        let mut model = sh_irradiance(&out.sh, n)[0].max(0.0);
        for l in &out.lights {
            let c: f64 = (0..3).map(|k| f64::from(l.direction[k]) * n[k]).sum();
            model += f64::from(l.rgb[0]) * c.max(0.0);
        }
        assert!(
            (model - e).abs() < 0.05 * e.max(0.2),
            "n {n:?}: {model} vs {e}"
        );
    }
}

#[test]
fn extraction_is_fast_on_a_2048_map() {
    let (env, _) = disc_map(2048, normalise([0.3, 0.4, 0.5]), 5.0, [20.0; 3], 0.1);
    let _ = extract_lights(&env, 8, 0.0, 1.0).unwrap();
    let start = std::time::Instant::now();
    let runs = 5;
    for _ in 0..runs {
        let _ = extract_lights(&env, 8, 30.0, 1.0).unwrap();
    }
    let ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    println!("2048x1024 extraction: {ms:.1} ms");
    // A loose bound for a shared machine (and debug builds).
    assert!(
        ms < if cfg!(debug_assertions) {
            5000.0
        } else {
            500.0
        }
    );
}

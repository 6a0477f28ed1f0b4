//! Renders on whatever adapter is there (lavapipe in CI, which
//! scripts/setup.sh installs). Without any Vulkan adapter the tests fail;
//! `FACERELIGHT_ALLOW_NO_GPU=1` (never set in CI) lets them print why and
//! pass instead, for machines that cannot run Vulkan at all.

use std::sync::Arc;

use facerelight_core::render::Take;

use facerelight_core::{
    AdapterChoice, Camera, DetailFormat, Face, FrameOptions, GBufferRenderer, GpuContext, Light,
    Material, Mesh, Renderer, Scene, TargetFormat,
};

fn context() -> Option<Arc<GpuContext>> {
    match GpuContext::new(AdapterChoice::Auto) {
        Ok(ctx) => Some(Arc::new(ctx)),
        Err(e) if std::env::var("FACERELIGHT_ALLOW_NO_GPU").is_ok_and(|v| v == "1") => {
            eprintln!("FACERELIGHT_ALLOW_NO_GPU=1: not running this GPU test: {e}");
            None
        }
        Err(e) => panic!("{e} (FACERELIGHT_ALLOW_NO_GPU=1 lets the GPU tests pass without one)"),
    }
}

fn quad() -> Mesh {
    // A square at z = 0 facing +z, seen from z = 10.
    let p = vec![
        [-1.0, -1.0, 0.0],
        [1.0, -1.0, 0.0],
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
    ];
    Mesh::new(p, None, None, vec![[0, 1, 2], [0, 2, 3]]).expect("valid quad")
}

fn camera(size: u32) -> Camera {
    let f = 4.0 * f64::from(size);
    let c = (f64::from(size) - 1.0) / 2.0;
    Camera {
        k: [[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]],
        // Looking down −z: x right, y down in the image.
        r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        t: [0.0, 0.0, 10.0],
        width: size,
        height: size,
    }
}

#[test]
fn flat_quad_under_a_frontal_light_is_uniform() {
    let Some(ctx) = context() else { return };
    let mut r = Renderer::new(ctx, 32, 32, TargetFormat::Rgba16Float).expect("renderer");
    let mesh = r.upload_mesh(&quad()).expect("upload");
    let scene = Scene {
        lights: vec![Light::directional([0.0, 0.0, 1.0], [0.5, 0.25, 1.0])],
        ambient: [0.1, 0.1, 0.1],
        sh_ambient: None,
        material: Material {
            ambient: [1.0; 3],
            diffuse: [0.8; 3],
            specular: [0.0; 3],
            shininess: 1.0,
            ..Material::default()
        },
    };
    r.render(
        &Face::new(&mesh),
        &camera(32),
        &scene,
        &FrameOptions::default(),
    )
    .expect("render");
    let img = r.read_back().expect("readback");
    // Centre pixel: 0.1 + 0.8 * colour * (n·l = 1).
    let px = &img.data[(16 * 32 + 16) * 4..(16 * 32 + 16) * 4 + 4];
    let expected = [0.1 + 0.4, 0.1 + 0.2, 0.1 + 0.8, 1.0];
    for (got, want) in px.iter().zip(expected) {
        assert!((got - want).abs() < 2e-3, "{px:?} vs {expected:?}");
    }
    // A corner pixel is background.
    assert_eq!(img.data[3], 0.0);
}

#[test]
fn doubling_passes_double_on_8_bit_targets() {
    let Some(ctx) = context() else { return };
    let mut r = Renderer::new(ctx, 16, 16, TargetFormat::Rgba8).expect("renderer");
    let mesh = r.upload_mesh(&quad()).expect("upload");
    let scene = Scene {
        lights: vec![Light::directional([0.0, 0.0, 1.0], [3.0, 1.0, 0.3])],
        ambient: [0.0; 3],
        sh_ambient: None,
        material: Material {
            ambient: [0.0; 3],
            diffuse: [0.25; 3],
            specular: [0.0; 3],
            shininess: 1.0,
            ..Material::default()
        },
    };
    for n in 0..=3u32 {
        r.render(
            &Face::new(&mesh),
            &camera(16),
            &scene,
            &FrameOptions {
                doubling_passes: Some(n),
                ..Default::default()
            },
        )
        .expect("render");
        let img = r.read_back().expect("readback");
        let px = &img.data[(8 * 16 + 8) * 4..(8 * 16 + 8) * 4 + 3];
        // 0.75, 0.25, 0.075: exact up to one step of 2^n / 255.
        for (got, want) in px.iter().zip([0.75_f32, 0.25, 0.075]) {
            assert!(
                (got - want).abs() <= (1u32 << n) as f32 / 255.0,
                "n={n}: {px:?}"
            );
        }
    }
}

#[test]
fn bad_camera_size_is_an_input_error() {
    let Some(ctx) = context() else { return };
    let mut r = Renderer::new(ctx, 16, 16, TargetFormat::Rgba8).expect("renderer");
    let mesh = r.upload_mesh(&quad()).expect("upload");
    let err = r
        .render(
            &Face::new(&mesh),
            &camera(32),
            &Scene::default(),
            &FrameOptions::default(),
        )
        .expect_err("size mismatch");
    assert!(err.to_string().contains("camera"), "{err}");
}

/// A frontal white light of `power` on a matte `diffuse` material.
fn frontal_scene(power: f32, diffuse: f32) -> Scene {
    Scene {
        lights: vec![Light::directional([0.0, 0.0, 1.0], [power; 3])],
        ambient: [0.0; 3],
        sh_ambient: None,
        material: Material {
            ambient: [0.0; 3],
            diffuse: [diffuse; 3],
            specular: [0.0; 3],
            shininess: 1.0,
            ..Material::default()
        },
    }
}

/// The red of the centre pixel of a 16×16 image.
fn centre(img: &facerelight_core::Image) -> f32 {
    img.data[(8 * 16 + 8) * 4]
}

#[test]
fn frames_copied_in_their_own_submission_read_back_the_same() {
    let Some(ctx) = context() else { return };
    let mut r = Renderer::new(ctx, 16, 16, TargetFormat::Rgba8).expect("renderer");
    let mesh = r.upload_mesh(&quad()).expect("upload");
    let scene = |power: f32| frontal_scene(power, 0.5);
    let staged = FrameOptions {
        read_back: true,
        ..Default::default()
    };
    // Alternating the two ways and two scenes: each read returns its own frame.
    for (power, options) in [
        (1.0, staged),
        (0.5, FrameOptions::default()),
        (0.5, staged),
        (1.0, FrameOptions::default()),
    ] {
        r.render(&Face::new(&mesh), &camera(16), &scene(power), &options)
            .expect("render");
        let got = centre(&r.read_back().expect("readback"));
        assert!((got - 0.5 * power).abs() <= 1.0 / 255.0, "{power}: {got}");
        // A second read of the same frame copies it again and agrees.
        assert_eq!(centre(&r.read_back().expect("readback")), got);
    }
}

#[test]
fn native_readback_holds_the_float_readback_unconverted() {
    let Some(ctx) = context() else { return };
    for format in [TargetFormat::Rgba8, TargetFormat::Rgba16Float] {
        let mut r = Renderer::new(Arc::clone(&ctx), 16, 16, format).expect("renderer");
        let mesh = r.upload_mesh(&quad()).expect("upload");
        let scene = Scene {
            lights: vec![Light::directional([0.3, 0.2, 1.0], [0.9, 0.6, 0.3])],
            ambient: [0.05; 3],
            sh_ambient: None,
            material: Material {
                ambient: [1.0; 3],
                diffuse: [0.7; 3],
                specular: [0.2; 3],
                shininess: 8.0,
                ..Material::default()
            },
        };
        let options = FrameOptions {
            read_back: true,
            ..Default::default()
        };
        r.render(&Face::new(&mesh), &camera(16), &scene, &options)
            .expect("render");
        let native = r.read_back_native().expect("native readback");
        let float = r.read_back().expect("readback");
        assert_eq!(
            (native.width, native.height, native.format),
            (16, 16, format)
        );
        let decoded: Vec<f32> = match format {
            TargetFormat::Rgba8 => native.bytes.iter().map(|&b| f32::from(b) / 255.0).collect(),
            TargetFormat::Rgba16Float => native
                .bytes
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
        };
        assert_eq!(decoded, float.data, "{format:?}");
        assert!(
            decoded.iter().any(|&v| v > 0.1),
            "{format:?}: something is lit"
        );
    }
}

#[test]
fn detail_scale_is_the_smallest_power_of_two_at_or_above_the_largest_multiplier() {
    for (max, scale) in [
        (0.0, 1.0),
        (0.5, 1.0),
        (1.0, 1.0),
        (1.001, 2.0),
        (4.0, 4.0),
        (14.37, 16.0),
    ] {
        assert_eq!(DetailFormat::Rgba8.scale_for(max), scale, "max {max}");
        assert_eq!(DetailFormat::Rgba16Float.scale_for(max), 1.0);
    }
    assert!(DetailFormat::parse("rgba4").is_err());
    assert_eq!(DetailFormat::parse("rgba8").ok(), Some(DetailFormat::Rgba8));
}

#[test]
fn eight_bit_detail_renders_the_multipliers_it_stores() {
    let Some(ctx) = context() else { return };
    let mut r = Renderer::new(ctx, 16, 16, TargetFormat::Rgba16Float).expect("renderer");
    let uvs = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
    let q = quad();
    let mesh = Mesh::new(q.positions.clone(), None, Some(uvs), q.indices.clone()).expect("quad");
    let mesh = r.upload_mesh(&mesh).expect("upload");
    let scene = Scene {
        lights: vec![Light::directional([0.0, 0.0, 1.0], [1.0; 3])],
        ambient: [0.0; 3],
        sh_ambient: None,
        material: Material {
            ambient: [0.0; 3],
            diffuse: [0.25; 3],
            specular: [0.0; 3],
            shininess: 1.0,
            ..Material::default()
        },
    };
    for m in [0.3_f32, 1.0, 2.5] {
        // Uniform m but for one corner texel of 7: the 8-bit texture then
        // stores m / 8, and the centre pixel filters texels of m only.
        let mut rgb = vec![m; 8 * 8 * 3];
        rgb[..3].copy_from_slice(&[7.0; 3]);
        let mut centre = |format| {
            let detail = r.upload_detail_as(8, 8, &rgb, format).expect("detail");
            r.render(
                &Face {
                    detail: Some(&detail),
                    ..Face::new(&mesh)
                },
                &camera(16),
                &scene,
                &FrameOptions::default(),
            )
            .expect("render");
            let img = r.read_back().expect("readback");
            (detail.scale, img.data[(8 * 16 + 8) * 4])
        };
        let (half_scale, half) = centre(DetailFormat::Rgba16Float);
        let (byte_scale, byte) = centre(DetailFormat::Rgba8);
        assert_eq!((half_scale, byte_scale), (1.0, 8.0));
        assert!((half - 0.25 * m).abs() <= 2e-3 * m, "m {m}: half {half}");
        // The square of the stored 8-bit root, times the scale.
        let stored = ((m / 8.0).sqrt() * 255.0).round() / 255.0;
        let want = 0.25 * stored * stored * 8.0;
        assert!(
            (byte - want).abs() <= 2e-3 * want,
            "m {m}: 8-bit {byte} vs {want}"
        );
        // Within one 8-bit step of the root of m itself.
        assert!(
            (byte - 0.25 * m).abs() <= 0.25 * 2.0 * (8.0 * m).sqrt() / 255.0,
            "m {m}"
        );
    }
}

#[test]
fn queued_readbacks_come_back_in_order_while_later_frames_draw() {
    let Some(ctx) = context() else { return };
    let mut r = Renderer::new(ctx, 16, 16, TargetFormat::Rgba8).expect("renderer");
    let mesh = r.upload_mesh(&quad()).expect("upload");
    let scene = |power: f32| frontal_scene(power, 1.0);
    let queued = FrameOptions {
        read_back: true,
        ..Default::default()
    };
    let power = |k: usize| 0.1 + 0.08 * k as f32;
    // One frame deep: frame k is queued, then frame k - 1 is read.
    for k in 0..10 {
        r.render(&Face::new(&mesh), &camera(16), &scene(power(k)), &queued)
            .expect("render");
        if k > 0 {
            let got = centre(&r.read_back().expect("readback"));
            assert!(
                (got - power(k - 1)).abs() <= 1.0 / 255.0,
                "frame {k}: {got}"
            );
        }
    }
    assert_eq!(r.queued_readbacks(), 1);
    let got = centre(&r.read_back().expect("readback"));
    assert!((got - power(9)).abs() <= 1.0 / 255.0, "last: {got}");
    // Queue full: a clear error, and nothing drawn.
    for k in 0..facerelight_core::render::MAX_QUEUED_READBACKS {
        r.render(&Face::new(&mesh), &camera(16), &scene(power(k)), &queued)
            .expect("render");
    }
    let err = r
        .render(&Face::new(&mesh), &camera(16), &scene(0.9), &queued)
        .expect_err("queue full");
    assert!(err.to_string().contains("read_back"), "{err}");
    // Native and float reads take from the same queue, oldest first.
    let first = r.read_back_native().expect("native");
    assert!((f32::from(first.bytes[(8 * 16 + 8) * 4]) / 255.0 - power(0)).abs() <= 1.0 / 255.0);
    let second = centre(&r.read_back().expect("readback"));
    assert!((second - power(1)).abs() <= 1.0 / 255.0, "{second}");
    // The newest can be taken first, leaving the older ones in order.
    let newest = centre(&r.read_back_taking(Take::Newest).expect("readback"));
    let k = facerelight_core::render::MAX_QUEUED_READBACKS - 1;
    assert!((newest - power(k)).abs() <= 1.0 / 255.0, "{newest}");
    let third = centre(&r.read_back_taking(Take::Oldest).expect("readback"));
    assert!((third - power(2)).abs() <= 1.0 / 255.0, "{third}");
    r.drop_queued_readbacks();
    assert_eq!(r.queued_readbacks(), 0);
    // With nothing queued, a read copies the last frame drawn.
    r.render(
        &Face::new(&mesh),
        &camera(16),
        &scene(0.5),
        &FrameOptions::default(),
    )
    .expect("render");
    r.finish_previous().expect("finish previous");
    let last = centre(&r.read_back().expect("readback"));
    assert!((last - 0.5).abs() <= 1.0 / 255.0, "{last}");
}

/// Sizes over the device's limits are refused before anything is made,
/// with an input error that names the argument and the limit.
#[test]
fn sizes_over_the_device_limits_are_refused_naming_the_limit() {
    use facerelight_core::error::Error;
    let Some(ctx) = context() else { return };
    let limits = ctx.device.limits();
    let max_side = limits.max_texture_dimension_2d;
    let input = |e: Option<Error>| -> String {
        match e {
            Some(Error::Input(e)) => e.to_string(),
            Some(other) => panic!("expected an input error, got {other}"),
            None => panic!("expected an error"),
        }
    };
    let wide = input(Renderer::new(Arc::clone(&ctx), max_side + 1, 1, TargetFormat::Rgba8).err());
    assert!(wide.starts_with("size:"), "{wide}");
    assert!(wide.contains(&max_side.to_string()), "{wide}");
    assert!(wide.contains("max_texture_dimension_2d"), "{wide}");

    // Half floats: 8 bytes a pixel, so this side's readback buffer is just
    // over the device's largest buffer.
    let side = ((limits.max_buffer_size / 8) as f64).sqrt() as u32 + 1;
    if side <= max_side {
        let big =
            input(Renderer::new(Arc::clone(&ctx), side, side, TargetFormat::Rgba16Float).err());
        assert!(big.starts_with("size:"), "{big}");
        assert!(big.contains("max_buffer_size"), "{big}");
        assert!(big.contains(&limits.max_buffer_size.to_string()), "{big}");
    }

    let mut r = Renderer::new(Arc::clone(&ctx), 8, 8, TargetFormat::Rgba8).expect("renderer");
    let side = ((limits.max_buffer_size / 16) as f64).sqrt() as u32 + 1;
    if side <= max_side {
        let g = input(r.gbuffer(&quad(), &camera(side)).err());
        assert!(g.starts_with("camera:"), "{g}");
        assert!(
            g.contains("G-buffer") && g.contains("max_buffer_size"),
            "{g}"
        );
    }
    // The renderer still draws after the refusals.
    let g = r
        .gbuffer(&quad(), &camera(8))
        .expect("a G-buffer within the limits");
    assert!(g.triangle.iter().any(|&t| t != u32::MAX));
}

/// A frontal light with a specular part, on a matte material: only the eye
/// highlights reflect it specularly.
fn specular_scene() -> Scene {
    Scene {
        lights: vec![Light::directional([0.0, 0.0, 1.0], [0.5; 3])],
        ..frontal_scene(0.5, 0.5)
    }
}

#[test]
fn plan_with_the_camera_is_what_render_runs() {
    let Some(ctx) = context() else { return };
    let mut r = Renderer::new(ctx, 16, 16, TargetFormat::Rgba8).expect("renderer");
    let mesh = r.upload_mesh(&quad()).expect("upload");
    let eyes = r
        .upload_eyes(&[[0.0, 0.0, 0.2]], [0.0, 0.0, 1.0], 0.5)
        .expect("eyes");
    let face = Face {
        eyes: Some(&eyes),
        ..Face::new(&mesh)
    };
    let scene = specular_scene();
    let options = FrameOptions {
        shadows: true,
        eyes: true,
        ..Default::default()
    };
    for frame in 0..2 {
        let planned = r
            .plan(&face, Some(&camera(16)), &scene, &options)
            .expect("plan");
        let drawn = r
            .render(&face, &camera(16), &scene, &options)
            .expect("render");
        assert_eq!(planned, drawn, "frame {frame}");
        assert!(drawn.eyes);
        // The second frame finds the first frame's shadow map valid.
        assert_eq!(drawn.shadows[0].redraw, frame == 0);
    }
}

#[test]
fn eyes_belong_to_the_face_they_are_passed_with() {
    let Some(ctx) = context() else { return };
    let draw = |r: &mut Renderer, face: &Face<'_>| {
        let options = FrameOptions {
            eyes: true,
            ..Default::default()
        };
        let plan = r
            .render(face, &camera(64), &specular_scene(), &options)
            .expect("render");
        (plan.eyes, r.read_back().expect("readback").data)
    };
    let mut r =
        Renderer::new(Arc::clone(&ctx), 64, 64, TargetFormat::Rgba16Float).expect("renderer");
    let mesh = r.upload_mesh(&quad()).expect("upload");
    let eyes = r
        .upload_eyes(&[[0.0, 0.0, 0.0]], [0.0, 0.0, 1.0], 1.0)
        .expect("eyes");
    let with_eyes = Face {
        eyes: Some(&eyes),
        ..Face::new(&mesh)
    };
    let (drawn, a) = draw(&mut r, &with_eyes);
    assert!(drawn);
    let (drawn, b) = draw(&mut r, &Face::new(&mesh));
    assert!(!drawn, "the eyes of the face drawn before");
    assert_ne!(a, b, "the highlights add nothing");
    // The face without eyes draws as on a renderer that never saw any.
    let mut fresh = Renderer::new(ctx, 64, 64, TargetFormat::Rgba16Float).expect("renderer");
    let mesh = fresh.upload_mesh(&quad()).expect("upload");
    assert_eq!(draw(&mut fresh, &Face::new(&mesh)), (false, b));
    // No centres: refused, naming the argument.
    let err = r
        .upload_eyes(&[], [0.0, 0.0, 1.0], 1.0)
        .err()
        .expect("no eyes");
    assert!(err.to_string().starts_with("eyes:"), "{err}");
}

#[test]
fn gbuffer_needs_no_renderer() {
    let Some(ctx) = context() else { return };
    let g = GBufferRenderer::new(Arc::clone(&ctx))
        .render(&quad(), &camera(8))
        .expect("gbuffer");
    let mut r = Renderer::new(ctx, 4, 4, TargetFormat::Rgba8).expect("renderer");
    assert_eq!(r.gbuffer(&quad(), &camera(8)).expect("gbuffer"), g);
    assert_eq!((g.width, g.height), (8, 8));
    assert!(g.triangle.iter().any(|&t| t != u32::MAX));
}

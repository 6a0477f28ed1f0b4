//! The frame planner without a GPU: `plan_frame` on hand-made inputs.

use facerelight_core::mesh::Bounds;
use facerelight_core::render::plan::{
    plan_frame, plan_frame_reusing, sampled_peaks, shadow_spread, shadow_texel_world, DetailFacts,
    FramePlan, MeshFacts, PlanInputs, ShadeCache, ShadowCache, SHADOW_DEPTH_SHARE,
    SHADOW_DEPTH_SLICES,
};
use facerelight_core::render::{
    DetailFormat, FrameOptions, Lighting, Shading, MAX_DOUBLING_PASSES, MAX_PCF_RADIUS,
};
use facerelight_core::{
    Camera, Error, Light, Material, Scene, SpecularModel, TargetFormat, SKIN_F0,
};
use glam::Vec3;

/// A flat 2 x 2 mesh at the origin facing +z, of 1000 triangles.
const SAMPLES: [([f32; 3], [f32; 3]); 1] = [([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])];

fn mesh(id: u64) -> MeshFacts<'static> {
    MeshFacts {
        id,
        bounds: Bounds {
            min: Vec3::new(-1.0, -1.0, 0.0),
            max: Vec3::new(1.0, 1.0, 0.0),
        },
        triangle_count: 1000,
        samples: &SAMPLES,
        caster_triangles: 1000,
        caster_error_world: 0.0,
    }
}

/// A light of diffuse `power` from `direction`; the material reflects
/// diffuse light only, so the scene peaks at the lights' summed power.
fn scene(lights: Vec<Light>) -> Scene {
    Scene {
        lights,
        ambient: [0.0; 3],
        sh_ambient: None,
        material: Material {
            ambient: [0.0; 3],
            diffuse: [1.0; 3],
            specular: [0.0; 3],
            shininess: 10.0,
            ..Material::default()
        },
    }
}

fn frontal(power: f32) -> Light {
    Light::directional([0.0, 0.0, 1.0], [power; 3])
}

/// Looking down −z at the mesh from `distance`, 512 pixels a side.
fn camera(distance: f64) -> Camera {
    Camera {
        k: [[2048.0, 0.0, 255.5], [0.0, 2048.0, 255.5], [0.0, 0.0, 1.0]],
        r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        t: [0.0, 0.0, distance],
        width: 512,
        height: 512,
    }
}

fn inputs<'a>(scene: &'a Scene, options: &'a FrameOptions) -> PlanInputs<'a> {
    PlanInputs {
        mesh: mesh(1),
        detail: None,
        has_eyes: false,
        camera: None,
        scene,
        options,
        target: TargetFormat::Rgba8,
        image_size: (512, 512),
        shadow_map_size: 1024,
        inter_stage_variables: 64,
    }
}

fn plan(inputs: &PlanInputs<'_>) -> FramePlan {
    plan_frame(inputs, &ShadowCache::new()).expect("plan")
}

/// (runs, reason) of the pass named `name`.
fn pass<'p>(plan: &'p FramePlan, name: &str) -> (bool, &'p str) {
    let p = plan
        .passes
        .iter()
        .find(|p| p.pass == name)
        .unwrap_or_else(|| panic!("no pass {name:?} in\n{}", plan.explain()));
    (p.runs, &p.reason)
}

fn with_shadows() -> FrameOptions {
    FrameOptions {
        shadows: true,
        ..Default::default()
    }
}

#[test]
fn dark_lights_are_dropped_unless_every_pass_is_forced() {
    let s = scene(vec![frontal(0.0), frontal(0.5)]);
    let options = FrameOptions::default();
    let p = plan(&inputs(&s, &options));
    assert_eq!(p.lights, vec![1]);
    assert_eq!(pass(&p, "light 0"), (false, "zero power: dropped"));
    let forced = FrameOptions {
        force_all_passes: true,
        ..options
    };
    let p = plan(&inputs(&s, &forced));
    assert_eq!(p.lights, vec![0, 1]);
    assert!(p.passes.iter().all(|p| p.pass != "light 0"));
}

#[test]
fn shadows_skip_lights_that_cast_none_or_miss_the_mesh() {
    let mut no_shadow = frontal(0.5);
    no_shadow.casts_shadow = false;
    let behind = Light::directional([0.0, 0.0, -1.0], [0.5; 3]);
    let s = scene(vec![no_shadow, behind, frontal(0.5)]);
    let options = with_shadows();
    let p = plan(&inputs(&s, &options));
    assert_eq!(pass(&p, "shadow 0"), (false, "the light casts no shadow"));
    assert_eq!(
        pass(&p, "shadow 1"),
        (false, "the light faces away from the mesh")
    );
    let (runs, reason) = pass(&p, "shadow 2");
    assert!(runs);
    assert_eq!(
        reason,
        "depth from the light into layer 0 (1024² texels, depth slice 0 of 64, cleared) of \
         the mesh's 1000 triangles"
    );
    assert_eq!(p.shadows.len(), 1);
    assert_eq!((p.shadows[0].light, p.shadows[0].layer), (2, 0));
    // 1.5 texels of the 2 sqrt(2) / 1024 texel at the mesh.
    let texel = 2.0 * 2.0_f32.sqrt() / 1024.0;
    assert!((p.shadows[0].normal_offset - 1.5 * texel).abs() < 1e-7);
    // Without shadows asked for, no shadow pass is planned at all.
    let p = plan(&inputs(&s, &FrameOptions::default()));
    assert!(p.shadows.is_empty());
    assert!(p.passes.iter().all(|p| !p.pass.starts_with("shadow")));
}

#[test]
fn forced_shadow_maps_are_drawn_but_not_read() {
    let mut no_shadow = frontal(0.5);
    no_shadow.casts_shadow = false;
    let s = scene(vec![no_shadow]);
    let options = FrameOptions {
        force_all_passes: true,
        ..with_shadows()
    };
    let p = plan(&inputs(&s, &options));
    assert_eq!(p.shadows.len(), 1);
    assert!(p.shadows[0].redraw && !p.shadows[0].used);
}

#[test]
fn a_valid_cached_map_is_not_drawn_again() {
    let s = scene(vec![frontal(0.5)]);
    // Reusing work between frames: redraws go into depth slices.
    let options = FrameOptions {
        reuse_lights: true,
        ..with_shadows()
    };
    let inputs = inputs(&s, &options);
    let mut cache = ShadowCache::new();
    let first = plan_frame(&inputs, &cache).expect("plan");
    assert!(first.shadows[0].redraw);
    assert_eq!(first.shadows[0].slice, 0);
    cache.record(inputs.mesh.id, &s, &first);
    let second = plan_frame(&inputs, &cache).expect("plan");
    assert!(!second.shadows[0].redraw);
    assert_eq!(second.shadows[0].slice, 0);
    assert_eq!(
        pass(&second, "shadow 0"),
        (false, "layer 0 still valid: mesh and light unchanged")
    );
    // Another mesh, or the light moved: drawn again, into the next slice.
    let other = PlanInputs {
        mesh: mesh(2),
        ..inputs
    };
    let p = plan_frame(&other, &cache).expect("plan");
    assert!(p.shadows[0].redraw);
    assert_eq!(p.shadows[0].slice, 1);
    assert!(!pass(&p, "shadow 0").1.contains("cleared"));
    let moved = scene(vec![Light::directional([0.1, 0.0, 1.0], [0.5; 3])]);
    let p = plan_frame(
        &PlanInputs {
            scene: &moved,
            ..inputs
        },
        &cache,
    )
    .expect("plan");
    assert!(p.shadows[0].redraw);
    // Forced: drawn even though the map is valid.
    let forced = FrameOptions {
        force_all_passes: true,
        ..options
    };
    let p = plan_frame(
        &PlanInputs {
            options: &forced,
            ..inputs
        },
        &cache,
    )
    .expect("plan");
    assert!(p.shadows[0].redraw);
    // The slices cycle and the first of each cycle clears the layer.
    for k in 1..=SHADOW_DEPTH_SLICES {
        let p = plan_frame(
            &PlanInputs {
                options: &forced,
                ..inputs
            },
            &cache,
        )
        .expect("plan");
        assert_eq!(p.shadows[0].slice, k % SHADOW_DEPTH_SLICES);
        cache.record(inputs.mesh.id, &s, &p);
    }
}

#[test]
fn without_reuse_every_map_is_drawn_into_a_cleared_layer() {
    let s = scene(vec![frontal(0.5)]);
    let reusing = FrameOptions {
        reuse_lights: true,
        ..with_shadows()
    };
    let whole = with_shadows();
    assert!(
        !whole.reuse_lights,
        "frames depend only on their inputs by default"
    );
    let fresh = inputs(&s, &whole);
    let mut cache = ShadowCache::new();
    // Frames that reuse work redraw another mesh's map into slice 1...
    let p = plan_frame(&inputs(&s, &reusing), &cache).expect("plan");
    cache.record(fresh.mesh.id, &s, &p);
    let other = PlanInputs {
        mesh: mesh(2),
        ..inputs(&s, &reusing)
    };
    let p = plan_frame(&other, &cache).expect("plan");
    assert_eq!(p.shadows[0].slice, 1);
    cache.record(2, &s, &p);
    // ...and a frame that does not draws it again, cleared, as a fresh renderer would.
    let back = PlanInputs {
        mesh: mesh(2),
        ..fresh
    };
    let p = plan_frame(&back, &cache).expect("plan");
    assert!(p.shadows[0].redraw && p.shadows[0].slice == 0);
    assert!(
        pass(&p, "shadow 0").1.contains("cleared"),
        "{}",
        p.explain()
    );
    cache.record(2, &s, &p);
    // A map drawn cleared stays valid for it; a redraw clears again.
    let p = plan_frame(&back, &cache).expect("plan");
    assert!(!p.shadows[0].redraw && p.shadows[0].slice == 0);
    let p = plan_frame(&fresh, &cache).expect("plan");
    assert!(p.shadows[0].redraw && p.shadows[0].slice == 0);
}

#[test]
fn no_doubling_passes_unless_the_papers_count_is_asked_for() {
    // Light x detail is computed in float and clamps once, at the write.
    let s = scene(vec![frontal(3.0)]);
    let options = FrameOptions::default();
    let p = plan(&inputs(&s, &options));
    assert_eq!(p.doubling_passes, 0);
    let (runs, why) = pass(&p, "doubling");
    assert!(!runs && why.starts_with("none needed"), "{why}");
}

#[test]
fn doubling_passes_cover_the_brightest_pixel_on_8_bit_targets_only() {
    let s = scene(vec![frontal(3.0)]);
    let options = FrameOptions {
        paper_doubling: true,
        ..Default::default()
    };
    let p = plan(&inputs(&s, &options));
    assert_eq!(p.doubling_passes, 2);
    assert_eq!(
        pass(&p, "doubling"),
        (
            true,
            "2 pass(es) as the paper's engine: brightest texel x light = 3.000 <= 2^2"
        )
    );
    // A detail texture of multipliers up to 2 doubles the brightest pixel.
    let detail = DetailFacts {
        format: DetailFormat::Rgba8,
        scale: 2.0,
        max_value: 2.0,
        occlusion: false,
        id: 1,
    };
    let p = plan(&PlanInputs {
        detail: Some(detail),
        ..inputs(&s, &options)
    });
    assert_eq!(p.doubling_passes, 3);
    assert!(pass(&p, "lighting")
        .1
        .ends_with("x detail texture (8-bit, x2)"));
    // Dim: none.
    let dim = scene(vec![frontal(0.9)]);
    assert_eq!(plan(&inputs(&dim, &options)).doubling_passes, 0);
    // Float targets clamp nothing before the end.
    let p = plan(&PlanInputs {
        target: TargetFormat::Rgba16Float,
        ..inputs(&s, &options)
    });
    assert_eq!(p.doubling_passes, 0);
    assert_eq!(
        pass(&p, "doubling"),
        (false, "float target: nothing clamps before the end")
    );
    // As many as asked, on either target.
    let asked = FrameOptions {
        doubling_passes: Some(3),
        ..options
    };
    for target in [TargetFormat::Rgba8, TargetFormat::Rgba16Float] {
        let p = plan(&PlanInputs {
            target,
            ..inputs(&s, &asked)
        });
        assert_eq!(p.doubling_passes, 3);
        assert_eq!(pass(&p, "doubling"), (true, "3 pass(es) as asked"));
    }
}

#[test]
fn frame_options_are_checked() {
    let s = scene(vec![frontal(0.5)]);
    let too_many = FrameOptions {
        doubling_passes: Some(MAX_DOUBLING_PASSES + 1),
        ..Default::default()
    };
    let wide = FrameOptions {
        pcf_radius: MAX_PCF_RADIUS + 1,
        ..Default::default()
    };
    for (options, arg) in [(too_many, "doubling_passes"), (wide, "pcf_radius")] {
        let err = plan_frame(&inputs(&s, &options), &ShadowCache::new()).expect_err(arg);
        assert!(matches!(err, Error::Input(_)), "{err}");
        assert!(err.to_string().starts_with(arg), "{err}");
        assert!(options.validate().is_err());
    }
    let widest = FrameOptions {
        pcf_radius: MAX_PCF_RADIUS,
        doubling_passes: Some(MAX_DOUBLING_PASSES),
        ..Default::default()
    };
    assert!(widest.validate().is_ok());
    assert!(plan_frame(&inputs(&s, &widest), &ShadowCache::new()).is_ok());
}

#[test]
fn deferred_lighting_where_it_pays_for_the_camera() {
    let one = scene(vec![frontal(0.5)]);
    let options = FrameOptions::default();
    // No camera: the mesh fills the image, about 524 pixels a triangle.
    let p = plan(&inputs(&one, &options));
    assert!(!p.deferred);
    assert_eq!(
        pass(&p, "surface"),
        (
            false,
            "1 unshadowed light(s) on about 524 pixels a triangle: forward lighting is cheaper"
        )
    );
    assert_eq!(pass(&p, "lighting"), (true, "per-pixel Phong, 1 light(s)"));
    // Far away the mesh covers a few pixels: under one a triangle.
    let far = camera(1000.0);
    let p = plan(&PlanInputs {
        camera: Some(&far),
        ..inputs(&one, &options)
    });
    assert!(p.deferred);
    assert_eq!(
        pass(&p, "surface"),
        (
            true,
            "normal and uv per pixel: 1 light(s) on about 0 pixels a triangle cost more lit \
             forward"
        )
    );
    assert_eq!(
        pass(&p, "lighting"),
        (true, "deferred per-pixel Phong, 1 light(s)")
    );
    // Shadow maps: deferred on any mesh.
    let p = plan(&inputs(&one, &with_shadows()));
    assert!(p.deferred);
    assert_eq!(
        pass(&p, "surface").1,
        "normal and uv per pixel: 1 light(s) with shadow maps, each looked up once a pixel"
    );
    // As asked, and never per vertex or without the varyings.
    let forward = FrameOptions {
        shading: Shading::Forward,
        ..with_shadows()
    };
    let p = plan(&inputs(&one, &forward));
    assert!(!p.deferred);
    assert_eq!(pass(&p, "surface").1, "forward lighting as asked");
    let deferred = FrameOptions {
        shading: Shading::Deferred,
        ..options
    };
    let p = plan(&inputs(&one, &deferred));
    assert!(p.deferred);
    assert_eq!(
        pass(&p, "surface").1,
        "normal and uv per pixel: deferred as asked"
    );
    let per_vertex = FrameOptions {
        lighting: Lighting::PerVertex,
        ..deferred
    };
    let p = plan(&inputs(&one, &per_vertex));
    assert!(!p.deferred);
    assert_eq!(pass(&p, "surface").1, "per-vertex lighting is forward");
    let p = plan(&PlanInputs {
        inter_stage_variables: 15,
        ..inputs(&one, &deferred)
    });
    assert!(!p.deferred);
    assert!(pass(&p, "surface")
        .1
        .starts_with("forward lighting: the adapter passes 15"));
}

#[test]
fn eye_highlights_need_eyes_and_a_specular_light() {
    let mut specular = frontal(0.5);
    specular.diffuse = [0.0; 3];
    let mut matte = frontal(0.5);
    matte.specular = [0.0; 3];
    let lit = scene(vec![specular]);
    let unlit = scene(vec![matte]);
    let asked = FrameOptions {
        eyes: true,
        ..Default::default()
    };
    let with_eyes = |scene, options| PlanInputs {
        has_eyes: true,
        ..inputs(scene, options)
    };
    let p = plan(&with_eyes(&lit, &asked));
    assert!(p.eyes);
    assert_eq!(pass(&p, "eyes"), (true, "two specular hemispheres, added"));
    let p = plan(&inputs(&lit, &asked));
    assert_eq!(pass(&p, "eyes"), (false, "no eyes set"));
    assert!(!p.eyes);
    let p = plan(&with_eyes(&unlit, &asked));
    assert_eq!(pass(&p, "eyes"), (false, "no light has a specular part"));
    let unasked = FrameOptions::default();
    let p = plan(&with_eyes(&lit, &unasked));
    assert_eq!(pass(&p, "eyes"), (false, "not asked for"));
    // The highlights count towards the brightest pixel: 0.75 of specular.
    let bright = scene(vec![Light::directional([0.0, 0.0, 1.0], [0.75; 3])]);
    let counted = FrameOptions {
        paper_doubling: true,
        ..asked
    };
    assert_eq!(plan(&inputs(&bright, &counted)).doubling_passes, 0);
    assert_eq!(plan(&with_eyes(&bright, &counted)).doubling_passes, 1);
    // Forced: drawn without a specular light, but never without eyes.
    let forced = FrameOptions {
        force_all_passes: true,
        ..asked
    };
    assert!(plan(&with_eyes(&unlit, &forced)).eyes);
    assert!(!plan(&inputs(&unlit, &forced)).eyes);
}

#[test]
fn the_plan_explains_every_pass_in_order() {
    let s = scene(vec![frontal(0.0), frontal(3.0)]);
    let options = FrameOptions {
        eyes: true,
        ..with_shadows()
    };
    let p = plan(&inputs(&s, &options));
    let names: Vec<&str> = p.passes.iter().map(|p| p.pass.as_str()).collect();
    assert_eq!(
        names,
        [
            "light 0",
            "shadow 1",
            "static shade",
            "surface",
            "lighting",
            "eyes",
            "doubling"
        ]
    );
    assert!(p
        .explain()
        .lines()
        .next()
        .unwrap_or("")
        .starts_with("skip light 0"));
}

#[test]
fn microfacet_doubling_counts_the_peak_the_frame_sees() {
    // GGX (alpha 0.19, skin's f0) lit and seen head-on: at the mesh's one
    // sample n = v = l, so pi D V F n.l = (1 / alpha^2) (1 / 4) f0.
    let alpha = 0.19_f32;
    let mut s = scene(vec![frontal(1.0)]);
    s.material = Material {
        diffuse: [0.0; 3],
        specular: [1.0; 3],
        specular_model: SpecularModel::Ggx,
        roughness: alpha,
        ..s.material
    };
    let options = FrameOptions {
        paper_doubling: true,
        ..Default::default()
    };
    // Without a camera the analytic bound 1 / (2 alpha^3) = 73 holds.
    let blind = plan(&inputs(&s, &options));
    assert_eq!(blind.doubling_passes, 7, "{}", blind.explain());
    let cam = camera(10.0);
    let seen = plan(&PlanInputs {
        camera: Some(&cam),
        ..inputs(&s, &options)
    });
    let peak = 0.25 * SKIN_F0 / (alpha * alpha);
    assert!(peak < 1.0);
    assert_eq!(seen.doubling_passes, 0, "{}", seen.explain());
    let (_, fs) = sampled_peaks(
        &s.lights[0],
        &s.material,
        &SAMPLES,
        Vec3::new(0.0, 0.0, 10.0),
    );
    assert!(
        (fs - peak).abs() < 1e-5 * peak.max(1.0),
        "{fs} against {peak}"
    );
    // Seen at grazing, lit from the mirror direction: the lobe rises far
    // above its value head-on, and the count follows it.
    let v = Vec3::new(
        0.0,
        (80.0_f32).to_radians().sin(),
        (80.0_f32).to_radians().cos(),
    );
    let mirror = Light::directional([0.0, -v.y, v.z], [1.0; 3]);
    let (_, grazing) = sampled_peaks(&mirror, &s.material, &SAMPLES, v * 10.0);
    assert!(grazing > 4.0 && grazing <= 0.5 / alpha.powi(3), "{grazing}");
    // Phong keeps its analytic bound, camera or not.
    let phong = scene(vec![frontal(3.0)]);
    let p = plan(&PlanInputs {
        camera: Some(&cam),
        ..inputs(&phong, &options)
    });
    assert_eq!(p.doubling_passes, 2);
}

/// Plans a frame of `scene` seen by `cam` reusing `shade`, then records it
/// as the renderer does once the frame is drawn.
fn drawn_frame(shade: &mut ShadeCache, scene: &Scene, cam: &Camera) -> FramePlan {
    let options = FrameOptions {
        reuse_lights: true,
        ..Default::default()
    };
    let inputs = PlanInputs {
        camera: Some(cam),
        ..inputs(scene, &options)
    };
    let p = plan_frame_reusing(&inputs, &ShadowCache::new(), shade).expect("plan");
    shade.record(&inputs, &p);
    p
}

#[test]
fn lights_unchanged_over_two_frames_are_kept_and_read_until_one_changes() {
    let cam = camera(10.0);
    let mut shade = ShadeCache::new();
    let mut s = scene(vec![frontal(0.5), frontal(0.25), frontal(0.125)]);
    assert!(drawn_frame(&mut shade, &s, &cam).reuse.is_none());
    // Unchanged for one frame: not yet.
    assert!(drawn_frame(&mut shade, &s, &cam).reuse.is_none());
    let p = drawn_frame(&mut shade, &s, &cam);
    let r = p.reuse.clone().expect("kept");
    assert!(r.rebuild && r.kept == [0, 1, 2], "{}", p.explain());
    assert!(pass(&p, "static shade").0);
    let p = drawn_frame(&mut shade, &s, &cam);
    let r = p.reuse.clone().expect("kept");
    assert!(!r.rebuild && p.drawn_lights().is_empty());
    assert!(!pass(&p, "static shade").0);
    // Light 1 changes: the other two, unchanged before too, are kept anew.
    s.lights[1] = frontal(0.3);
    let p = drawn_frame(&mut shade, &s, &cam);
    let r = p.reuse.clone().expect("kept");
    assert!(r.rebuild && r.kept == [0, 2]);
    assert_eq!(p.drawn_lights(), [1]);
    s.lights[1] = frontal(0.35);
    let p = drawn_frame(&mut shade, &s, &cam);
    assert_eq!(
        p.reuse.map(|r| (r.rebuild, r.kept)),
        Some((false, vec![0, 2]))
    );
    // Another view: nothing kept.
    let moved = camera(11.0);
    let p = drawn_frame(&mut shade, &s, &moved);
    assert!(p.reuse.is_none());
    assert!(
        pass(&p, "static shade").1.contains("camera"),
        "{}",
        p.explain()
    );
}

#[test]
fn a_different_light_changing_every_frame_keeps_nothing() {
    let cam = camera(10.0);
    let mut shade = ShadeCache::new();
    let mut s = scene(vec![frontal(0.5), frontal(0.25), frontal(0.125)]);
    for k in 0..9 {
        s.lights[k % 3] = frontal(0.1 + 0.05 * k as f32);
        let p = drawn_frame(&mut shade, &s, &cam);
        assert!(p.reuse.is_none(), "{}", p.explain());
    }
}

#[test]
fn auto_lighting_is_per_vertex_only_where_triangles_are_under_a_fifth_of_a_pixel() {
    let s = scene(vec![frontal(0.5)]);
    let options = FrameOptions {
        lighting: Lighting::Auto,
        ..Default::default()
    };
    // The 2 x 2 mesh of 1000 triangles (focal 2048 px): from 10 units its
    // pixels give hundreds a triangle; from 600 units about 0.15 (the
    // planner counts half the triangles as facing the camera).
    for (distance, per_vertex) in [(10.0, false), (600.0, true)] {
        let cam = camera(distance);
        let p = plan(&PlanInputs {
            camera: Some(&cam),
            ..inputs(&s, &options)
        });
        assert_eq!(p.per_vertex, per_vertex, "{}", p.explain());
        let lighting = pass(&p, "lighting").1;
        let want = if per_vertex {
            "per-vertex (auto"
        } else {
            "per-pixel (auto"
        };
        assert!(lighting.contains(want), "{lighting}");
        if per_vertex {
            assert!(!p.deferred);
        }
    }
    // Asked for: as asked, however dense.
    let asked = FrameOptions {
        lighting: Lighting::PerPixel,
        ..Default::default()
    };
    let cam = camera(600.0);
    let p = plan(&PlanInputs {
        camera: Some(&cam),
        ..inputs(&s, &asked)
    });
    assert!(!p.per_vertex);
}

#[test]
fn a_broad_source_spreads_its_shadow_filter_over_its_penumbra() {
    // A point, or one tap: nothing to spread.
    assert_eq!(shadow_spread(0.0, 100.0, 2048, 1), 1.0);
    assert_eq!(shadow_spread(0.4, 100.0, 2048, 0), 1.0);
    // Half the penumbra, tan θ times a tenth of the radius, over the taps.
    for (theta, pcf) in [(0.05_f32, 1_u32), (0.2, 1), (0.2, 2), (0.5, 3)] {
        let want = (theta.tan() * SHADOW_DEPTH_SHARE * 100.0
            / shadow_texel_world(100.0, 2048)
            / pcf as f32)
            .max(1.0);
        let got = shadow_spread(theta, 100.0, 2048, pcf);
        assert!(
            (got - want).abs() < 1e-4 * want,
            "{theta} {pcf}: {got} {want}"
        );
        // In texels, whatever the mesh's size.
        assert!((shadow_spread(theta, 3.0, 2048, pcf) - got).abs() < 1e-3 * got);
    }
    assert!(shadow_spread(0.3, 100.0, 2048, 1) > shadow_spread(0.1, 100.0, 2048, 1));
    // A hemisphere-wide source stays finite.
    assert!(shadow_spread(std::f32::consts::FRAC_PI_2, 100.0, 2048, 1).is_finite());
}

#[test]
fn a_broad_light_widens_its_lookup_and_its_normal_offset() {
    let mut broad = frontal(0.5);
    broad.angular_radius = 0.3;
    let s = scene(vec![frontal(0.5), broad]);
    let options = FrameOptions {
        shadows: true,
        pcf_radius: 1,
        soft_shadows: true,
        ..Default::default()
    };
    let p = plan(&inputs(&s, &options));
    let (sharp, soft) = (&p.shadows[0], &p.shadows[1]);
    assert_eq!(sharp.spread, 1.0);
    assert!(soft.spread > 1.0);
    assert!((soft.normal_offset / sharp.normal_offset - soft.spread).abs() < 1e-4);
    assert!(
        pass(&p, "shadow 1").1.contains("texels apart"),
        "{}",
        p.explain()
    );
    assert!(!pass(&p, "shadow 0").1.contains("texels apart"));
    // Not asked for: every light's filter is the frame's.
    let hard = FrameOptions {
        soft_shadows: false,
        ..options
    };
    let p = plan(&inputs(&s, &hard));
    assert!(p.shadows.iter().all(|s| s.spread == 1.0));
}

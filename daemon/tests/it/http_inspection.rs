//! Inspection over HTTP: a capture that asks for it gets albedo, curvature, relief and
//! defects beside its normals (files, links, `meta.json`'s units, the quality figure), and
//! `relight.png` shades any capture for a light the query gives. Through the daemon's own
//! solvers ([`SolverSet`]) on the fake rig's Lambertian sphere (albedo 0.8 under unit
//! lights, ambient subtracted by the dark frame).

use std::sync::Arc;

use axum::http::{StatusCode, header};
use rig_solve::SolverKind;
use rigd::capture::fake::FakeSequencer;
use rigd::capture::{InspectionConfig, SchedulerOptions};
use rigd::http::HttpOptions;
use rigd::record::CaptureState;
use rigd::serve::solvers::SolverSet;

use crate::http_support::Api;

async fn api(enabled: bool) -> Api {
    let set = SolverSet::load(SolverKind::Ls, None).unwrap();
    Api::with_reconstructor(
        FakeSequencer::new().with_size(48, 48),
        Arc::new(set),
        SchedulerOptions {
            inspection: InspectionConfig {
                enabled,
                ..InspectionConfig::default()
            },
            ..SchedulerOptions::default()
        },
        HttpOptions::default(),
    )
    .await
}

fn png(bytes: &[u8]) -> image::RgbImage {
    image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .unwrap()
        .to_rgb8()
}

/// Mean brightness of the image's left and right thirds.
fn left_right(img: &image::RgbImage) -> (f64, f64) {
    let (w, h) = img.dimensions();
    let mean = |x0: u32, x1: u32| {
        let mut s = 0.0;
        for y in 0..h {
            for x in x0..x1 {
                s += f64::from(img.get_pixel(x, y)[1]);
            }
        }
        s / f64::from((x1 - x0) * h)
    };
    (mean(0, w / 3), mean(2 * w / 3, w))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_inspected_capture_serves_albedo_curvature_and_defects() {
    let api = api(false).await;
    let id = api.capture(r#"{"inspect": true}"#).await;
    let meta = api.finished(&id).await;
    assert_eq!(meta.state, CaptureState::Done, "{meta:?}");
    assert_eq!(meta.quality.defects, Some(0), "a clean sphere: {meta:?}");
    let i = meta.inspection.as_ref().expect("inspected");
    let s = i.summary.as_ref().expect("a summary");
    assert_eq!(
        (s.length_unit.as_str(), s.lighting.as_str()),
        ("px", "distant")
    );
    assert!(i.files.contains_key("curvature.npy"), "{i:?}");

    let v = api.get(&format!("/v1/captures/{id}")).await.json();
    for link in [
        "albedo_npy",
        "albedo_png",
        "curvature_npy",
        "defects_json",
        "relief_npy",
        "relight",
    ] {
        assert!(v["links"][link].is_string(), "no link {link}: {v}");
    }
    assert_eq!(v["quality"]["defects"], 0);

    // The albedo of the fake sphere is 0.8 in every channel.
    let a = api.get(&format!("/v1/captures/{id}/albedo.npy")).await;
    assert_eq!(a.status, StatusCode::OK);
    assert_eq!(a.header(header::CONTENT_TYPE).unwrap(), "application/x-npy");
    let albedo = crate::http_support::npy(&a.body);
    let (mut sum, mut n) = (0.0f64, 0);
    for ((y, x), &m) in meta_mask(&api, &id).await.indexed_iter() {
        if m {
            for c in 0..3 {
                sum += f64::from(albedo[[y, x, c]]);
                n += 1;
            }
        }
    }
    let mean = sum / f64::from(n);
    assert!((mean - 0.8).abs() < 0.02, "albedo {mean}");

    // Every map's EXR view holds the .npy's floats, a named channel per plane.
    for (exr, npy, names) in [
        ("albedo.exr", "albedo.npy", &["R", "G", "B"][..]),
        ("gradient.exr", "gradient.npy", &["p", "q"][..]),
        ("curvature.exr", "curvature.npy", &["mean", "gaussian"][..]),
        ("relief.exr", "relief.npy", &["height"][..]),
        ("defects.exr", "defects.npy", &["score"][..]),
    ] {
        let link = format!("{}_exr", exr.trim_end_matches(".exr"));
        assert_eq!(v["links"][&link], format!("/v1/captures/{id}/{exr}"), "{v}");
        let e = api.get(&format!("/v1/captures/{id}/{exr}")).await;
        assert_eq!(e.status, StatusCode::OK, "{exr}");
        assert_eq!(e.header(header::CONTENT_TYPE).unwrap(), "image/x-exr");
        let n = api.get(&format!("/v1/captures/{id}/{npy}")).await;
        let planes = npy_planes(&n.body);
        let channels = exr_channels(&e.body);
        assert_eq!(channels.len(), names.len(), "{exr}");
        for (name, values) in channels {
            let c = names.iter().position(|x| *x == name).expect(&name);
            let want: Vec<f32> = planes
                .index_axis(ndarray::Axis(2), c)
                .iter()
                .copied()
                .collect();
            assert!(
                want.iter().any(|x| *x != 0.0),
                "{npy} plane {c} is all zero"
            );
            assert_eq!(values, want, "{exr} channel {name}");
        }
    }

    let d = api.get(&format!("/v1/captures/{id}/defects.json")).await;
    assert_eq!(d.status, StatusCode::OK);
    let doc = d.json();
    assert_eq!(doc["defects"].as_array().unwrap().len(), 0);
    assert_eq!(doc["summary"]["length_unit"], "px");
    for name in ["albedo.png", "curvature.png", "defects.png"] {
        let r = api.get(&format!("/v1/captures/{id}/{name}")).await;
        assert_eq!(r.status, StatusCode::OK, "{name}");
        assert_eq!(png(&r.body).dimensions(), (48, 48), "{name}");
    }

    // Lit from +x, the right of the sphere is the bright side; from -x, the left.
    let r = api
        .get(&format!(
            "/v1/captures/{id}/relight.png?azimuth_deg=0&elevation_deg=20"
        ))
        .await;
    assert_eq!(r.status, StatusCode::OK, "{r:?}");
    let (l, rt) = left_right(&png(&r.body));
    assert!(rt > l + 40.0, "lit from +x: left {l}, right {rt}");
    let r = api
        .get(&format!("/v1/captures/{id}/relight.png?light=-1,0,0.3"))
        .await;
    let (l, rt) = left_right(&png(&r.body));
    assert!(l > rt + 40.0, "lit from -x: left {l}, right {rt}");
    let r = api
        .get(&format!("/v1/captures/{id}/relight.png?light=1,2"))
        .await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST);
    assert_eq!(r.code(), "invalid_query");
}

/// An `.npy` of H x W or H x W x C float32 as H x W x C.
fn npy_planes(bytes: &[u8]) -> ndarray::Array3<f32> {
    use ndarray_npy::ReadNpyExt;
    let a = ndarray::ArrayD::<f32>::read_npy(bytes).unwrap();
    let s = a.shape().to_vec();
    let c = s.get(2).copied().unwrap_or(1);
    a.into_shape_with_order((s[0], s[1], c)).unwrap()
}

/// Every channel of a one-layer OpenEXR file, by name, rows top to bottom.
fn exr_channels(bytes: &[u8]) -> Vec<(String, Vec<f32>)> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .unwrap();
    image
        .layer_data
        .channel_data
        .list
        .iter()
        .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_capture_exports_a_relightable_image_that_relights_like_the_part() {
    let api = api(false).await;
    let id = api.capture("{}").await;
    assert_eq!(api.finished(&id).await.state, CaptureState::Done);
    let v = api.get(&format!("/v1/captures/{id}")).await.json();
    assert_eq!(v["links"]["rti"], format!("/v1/captures/{id}/rti.tar"));
    let r = api
        .get(&format!("/v1/captures/{id}/rti.tar?basis=ptm"))
        .await;
    assert_eq!(r.status, StatusCode::OK, "{r:?}");
    assert_eq!(r.header(header::CONTENT_TYPE).unwrap(), "application/x-tar");
    let mut files = std::collections::BTreeMap::new();
    for e in tar::Archive::new(&r.body[..]).entries().unwrap() {
        let mut e = e.unwrap();
        let name = e.path().unwrap().to_string_lossy().into_owned();
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut e, &mut bytes).unwrap();
        files.insert(name, bytes);
    }
    let root = format!("{id}-rti");
    let info: serde_json::Value =
        serde_json::from_slice(&files[&format!("{root}/info.json")]).unwrap();
    assert_eq!(info["type"], "ptm");
    assert_eq!(info["colorspace"], "rgb");
    assert_eq!(info["nplanes"], 18);
    for name in ["lights.lp", "index.html"] {
        assert!(files.contains_key(&format!("{root}/{name}")), "{name}");
    }
    // The viewer's sum, written here from Relight's format alone: plane j is the term
    // [1, lx, ly, lx^2, lx ly, ly^2][j] of R, G, B; a coefficient is (byte/255 - bias) * scale.
    let scale: Vec<f64> = serde_json::from_value(info["materials"][0]["scale"].clone()).unwrap();
    let bias: Vec<f64> = serde_json::from_value(info["materials"][0]["bias"].clone()).unwrap();
    let planes: Vec<image::RgbImage> = (0..6)
        .map(|j| {
            let b = &files[&format!("{root}/plane_{j}.jpg")];
            image::load_from_memory_with_format(b, image::ImageFormat::Jpeg)
                .unwrap()
                .to_rgb8()
        })
        .collect();
    let shade = |l: [f64; 3]| {
        let t = [1.0, l[0], l[1], l[0] * l[0], l[0] * l[1], l[1] * l[1]];
        let (w, h) = planes[0].dimensions();
        image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([0, 1, 2].map(|c| {
                let v: f64 = (0..6)
                    .map(|j| {
                        let p = 3 * j + c;
                        let byte = f64::from(planes[j].get_pixel(x, y)[c]);
                        t[j] * (byte / 255.0 - bias[p]) * scale[p]
                    })
                    .sum();
                (255.0 * v).clamp(0.0, 255.0) as u8
            }))
        })
    };
    let (l, rt) = left_right(&shade([0.7, 0.0, 0.71]));
    assert!(rt > l + 15.0, "lit from +x: left {l}, right {rt}");
    let (l, rt) = left_right(&shade([-0.7, 0.0, 0.71]));
    assert!(l > rt + 15.0, "lit from -x: left {l}, right {rt}");

    for (query, code) in [
        ("basis=rbf", "invalid_query"),
        ("quality=0", "invalid_query"),
    ] {
        let r = api.get(&format!("/v1/captures/{id}/rti.tar?{query}")).await;
        assert_eq!(r.status, StatusCode::BAD_REQUEST, "{query}");
        assert_eq!(r.code(), code);
    }
}

async fn meta_mask(api: &Api, id: &rigd::store::CaptureId) -> ndarray::Array2<bool> {
    let r = api.get(&format!("/v1/captures/{id}/mask.png")).await;
    assert_eq!(r.status, StatusCode::OK);
    rig_diligent::png::decode_mask(&r.body, std::path::Path::new("mask.png")).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_configuration_decides_unless_the_request_says() {
    let api = api(true).await;
    let on = api.capture("{}").await;
    let off = api.capture(r#"{"inspect": false}"#).await;
    let on = api.finished(&on).await;
    let off = api.finished(&off).await;
    assert!(on.files.iter().any(|f| f == "defects.json"), "{on:?}");
    assert!(
        off.inspection.is_none() && off.quality.defects.is_none(),
        "{off:?}"
    );
    for name in ["albedo.npy", "albedo.exr", "relief.exr"] {
        let r = api.get(&format!("/v1/captures/{}/{name}", off.id)).await;
        assert_eq!(r.status, StatusCode::NOT_FOUND, "{name}");
        assert_eq!(r.code(), "no_such_file");
    }
    // Relighting needs only the normals: uniform grey albedo without an inspection.
    let r = api
        .get(&format!("/v1/captures/{}/relight.png", off.id))
        .await;
    assert_eq!(r.status, StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_solver_without_depth_keeps_its_normals_and_records_why() {
    // The fake solver integrates no depth: the inspection fails, the capture does not.
    let api = Api::new().await;
    let id = api.capture(r#"{"inspect": true}"#).await;
    let meta = api.finished(&id).await;
    assert_eq!(meta.state, CaptureState::Done, "{meta:?}");
    let i = meta.inspection.expect("recorded");
    assert!(i.error.unwrap().contains("depth"));
    assert!(meta.files.iter().any(|f| f == "normal.npy"));
    assert!(!meta.files.iter().any(|f| f == "albedo.npy"));
}

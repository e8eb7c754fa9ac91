//! Inspection on rig-sim renders with known defects: dents and scratches of several depths
//! carved into a plate, found by the defect map of least squares and the CNN under near and
//! distant lighting; albedo and curvature of a matte sphere against the truth.
//!
//! The truth of each defect is its footprint as rig-sim writes it (`defects_gt.png`,
//! [`rig_sim::render::defect_truth`]): the pixels whose true surface point lies within the
//! dent's radius or the groove's half width. A found defect is a true positive when it
//! touches a footprint (or a pixel beside one); a defect is detected when a found one does.

use rig_sim::render::Shape;
use rig_sim::render::sculpture::Feature;
use rig_sim::render_cmd::RenderOutput;
use rig_sim::scenes::{MaterialSpec, SceneFile, ShapeSpec};
use rig_solve::inspect::{self, Options as InspectOptions};
use rig_solve::nearfield::{self, Lighting, Options};
use rig_solve::{Classical, Solver};

use crate::support::render_rig16;

/// Depths (mm) of the carved defects; each depth gets one dent and one scratch.
pub const DEPTHS_MM: [f32; 4] = rig_sim::scenes::DEFECT_DEPTHS_MM;

/// The built-in scene `name` (a plate with carved defects) in `material`.
pub fn plate(name: &str, material: &str) -> SceneFile {
    let mut scene = SceneFile::load(name).unwrap();
    scene.objects[0].material = MaterialSpec::Preset(material.into());
    scene
}

/// Detection figures of one run.
#[derive(Debug)]
pub struct Detection {
    /// Per feature (dent, scratch per depth): found.
    pub found: Vec<bool>,
    /// Found defects that touch no footprint.
    pub false_positives: usize,
    /// Found defects.
    pub reported: usize,
}

impl Detection {
    pub fn precision(&self) -> f64 {
        if self.reported == 0 {
            return 1.0;
        }
        (self.reported - self.false_positives) as f64 / self.reported as f64
    }
}

/// Reconstructs `out` with `solver` under `lighting`, inspects it and scores the defects
/// against the render's truth, one entry of `found` per defect in label order.
pub fn detect(out: &RenderOutput, solver: &dyn Solver, lighting: Lighting) -> Detection {
    detect_with(out, solver, lighting, &InspectOptions::default())
}

/// [`detect`] with other inspection options.
pub fn detect_with(
    out: &RenderOutput,
    solver: &dyn Solver,
    lighting: Lighting,
    options: &InspectOptions,
) -> Detection {
    let stack = &out.stack;
    let rec = nearfield::reconstruct(
        solver,
        stack,
        &Options {
            lighting,
            ..Options::default()
        },
    )
    .unwrap();
    let ins = inspect::inspect_reconstruction(stack, &rec, options).unwrap();
    if let Ok(dir) = std::env::var("RIG_INSPECT_DUMP") {
        // Look at the maps: RIG_INSPECT_DUMP=/tmp/x cargo test ... inspect_sim
        let dir = std::path::Path::new(&dir).join(format!("{}-{lighting}", solver.kind()));
        std::fs::create_dir_all(&dir).unwrap();
        ins.write_to(&dir, &stack.mask).unwrap();
        rig_diligent::png::write_normal_png(&dir.join("normal.png"), &rec.normals, &stack.mask)
            .unwrap();
    }
    // A footprint pixel or its 8 neighbours.
    let (h, w) = stack.mask.dim();
    let mut owner = ndarray::Array2::<Option<usize>>::from_elem((h, w), None);
    for ((y, x), &label) in out.defects.labels.indexed_iter() {
        if label == 0 {
            continue;
        }
        for dy in -1i32..=1 {
            for dx in -1i32..=1 {
                let (yy, xx) = (y as i32 + dy, x as i32 + dx);
                if yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w {
                    owner[[yy as usize, xx as usize]] = Some(usize::from(label) - 1);
                }
            }
        }
    }
    let mut found = vec![false; out.defects.defects.len()];
    let mut false_positives = 0;
    // Label pixels by defect through the bounding boxes and the defective map.
    for d in &ins.defects.defects {
        let [c0, r0, c1, r1] = d.bbox_px;
        let mut hit = false;
        for y in r0..=r1 {
            for x in c0..=c1 {
                if ins.defects.defective[[y, x]]
                    && let Some(i) = owner[[y, x]]
                {
                    found[i] = true;
                    hit = true;
                }
            }
        }
        if !hit {
            false_positives += 1;
        }
    }
    Detection {
        found,
        false_positives,
        reported: ins.defects.defects.len(),
    }
}

/// The two solvers every detection is measured with: least squares and the shipped CNN.
struct Solvers {
    ls: Classical,
    cnn: rig_solve::Cnn,
}

impl Solvers {
    fn load() -> Solvers {
        Solvers {
            ls: Classical::least_squares(),
            cnn: rig_solve::load_cnn(None, &rig_solve::CnnOptions::default())
                .unwrap()
                .expect("the shipped model"),
        }
    }

    /// Each with its name.
    fn each(&self) -> [(&dyn Solver, &'static str); 2] {
        [(&self.ls, "ls"), (&self.cnn, "cnn")]
    }
}

fn table(name: &str, d: &Detection) -> String {
    let per: Vec<String> = DEPTHS_MM
        .iter()
        .enumerate()
        .map(|(i, depth)| {
            format!(
                "{depth} mm dent {} scratch {}",
                u8::from(d.found[2 * i]),
                u8::from(d.found[2 * i + 1])
            )
        })
        .collect();
    format!(
        "{name}: {} | reported {} false {} precision {:.2}",
        per.join(", "),
        d.reported,
        d.false_positives,
        d.precision()
    )
}

#[test]
fn least_squares_finds_the_deep_defects_of_a_matte_plate_and_little_else() {
    let out = render_rig16(&plate("defect-plate", "grey-matte"), 128);
    assert_eq!(out.defects.defects.len(), 2 * DEPTHS_MM.len());
    let near = detect(&out, &Classical::least_squares(), Lighting::Near);
    eprintln!("{}", table("grey-matte ls near", &near));
    // Every defect of 0.1 mm and deeper, dents and scratches.
    for i in 4..8 {
        assert!(near.found[i], "feature {i} missed: {near:?}");
    }
    assert!(near.precision() >= 0.8, "{near:?}");
}

/// Measured (128 px, mv12, seed 7), found / reported / false per run, all eight defects
/// (0.025-0.2 mm) found unless said: grey-matte ls near 8/8/0, distant 8/8/0; cnn near
/// 8/9/0, distant 7/10/0 (misses the 0.025 mm scratch); polished-steel ls near 8/10/2,
/// distant 8/10/2; cnn near 8/9/1, distant 8/12/2.
#[test]
fn detection_by_solver_lighting_and_material() {
    let solvers = Solvers::load();
    for material in ["grey-matte", "polished-steel"] {
        let out = render_rig16(&plate("defect-plate", material), 128);
        for (solver, name) in solvers.each() {
            for lighting in [Lighting::Near, Lighting::Distant] {
                let d = detect(&out, solver, lighting);
                let what = format!("{material} {name} {lighting}");
                eprintln!("{}", table(&what, &d));
                // Every defect of 0.05 mm and deeper, dents and scratches.
                for (i, found) in d.found.iter().enumerate().skip(2) {
                    assert!(found, "{what}: feature {i} missed: {d:?}");
                }
                assert!(d.precision() >= 0.75, "{what}: {d:?}");
            }
        }
    }
}

/// `defect-plate` with every defect a fifth as deep (5, 10, 20 and 40 micrometres): how far
/// down the sensor (mv12, 12-bit) and the solvers reach, on grey matte and polished steel
/// under near lighting. Measured (128 px, seed 7): both solvers on both materials find every
/// dent and scratch of 10 micrometres and deeper and neither of 5; reported / false: matte
/// ls 7 / 0, cnn 6 / 0; steel ls 10 / 4, cnn 6 / 0.
#[test]
fn micrometre_defects_on_a_plate() {
    let solvers = Solvers::load();
    for material in ["grey-matte", "polished-steel"] {
        let mut scene = plate("defect-plate", material);
        let ShapeSpec::Exact(Shape::Sculpture(s)) = &mut scene.objects[0].shape else {
            panic!("defect-plate is a sculpture");
        };
        for f in &mut s.features {
            if let Feature::Dent { depth, .. } | Feature::Groove { depth, .. } = f {
                *depth *= 0.2;
            }
        }
        let out = render_rig16(&scene, 128);
        let depths: Vec<f32> = out.defects.defects.iter().map(|d| d.depth_mm).collect();
        assert!(
            (depths[0] - 0.005).abs() < 1e-6 && (depths[7] - 0.04).abs() < 1e-6,
            "{depths:?}"
        );
        for (solver, name) in solvers.each() {
            let d = detect(&out, solver, Lighting::Near);
            let found = |k: usize| -> String {
                format!(
                    "{}{}",
                    u8::from(d.found[2 * k]),
                    u8::from(d.found[2 * k + 1])
                )
            };
            eprintln!(
                "micrometres {material} {name} near: 5 um {} 10 um {} 20 um {} 40 um {} | reported {} false {}",
                found(0),
                found(1),
                found(2),
                found(3),
                d.reported,
                d.false_positives
            );
            for (i, found) in d.found.iter().enumerate().skip(2) {
                assert!(
                    found,
                    "{material} {name}: defect {i} (10 um or deeper) missed: {d:?}"
                );
            }
        }
    }
}

/// Detection against size on `defect-sizes` (polished steel, 0.05 mm deep dents, bumps
/// and scratches of three sizes each), per solver and lighting. Measured (128 px, mv12,
/// seed 7; small, medium, large found, reported, false): ls near: every defect, 15
/// reported, 2 false; ls distant: every defect, 11, 0; cnn near and distant: all but the
/// 0.15 mm half-width scratch (one pixel wide), 9 and 10 reported, 0 false.
#[test]
fn detection_by_defect_size() {
    let solvers = Solvers::load();
    let out = render_rig16(&plate("defect-sizes", "polished-steel"), 128);
    let kinds: Vec<&str> = out.defects.defects.iter().map(|d| d.kind).collect();
    assert_eq!(
        kinds,
        [
            "dent", "dent", "dent", "bump", "bump", "bump", "scratch", "scratch", "scratch"
        ]
    );
    for (solver, name) in solvers.each() {
        for lighting in [Lighting::Near, Lighting::Distant] {
            let d = detect(&out, solver, lighting);
            let row = |k: usize| -> String {
                (0..3)
                    .map(|i| if d.found[3 * k + i] { '1' } else { '0' })
                    .collect()
            };
            eprintln!(
                "defect-sizes {name} {lighting}: dents {} bumps {} scratches {} | reported {} false {} precision {:.2}",
                row(0),
                row(1),
                row(2),
                d.reported,
                d.false_positives,
                d.precision()
            );
            let what = format!("{name} {lighting}");
            // The medium and large of every kind (radius 1 mm, half width 0.3 mm and up).
            for k in 0..3 {
                for i in 1..3 {
                    assert!(
                        d.found[3 * k + i],
                        "{what}: defect {} missed: {d:?}",
                        3 * k + i
                    );
                }
            }
            assert!(d.precision() >= 0.8, "{what}: {d:?}");
        }
    }
}

/// `steel-plate`'s own features (the paper's polished-steel case): its machined grooves,
/// ring and dents (0.4-0.8 mm deep) and its field of 60 fine scratches (0.16-0.5 mm wide,
/// 0.02-0.13 mm deep), found by least squares and the CNN under near lighting at 192 px
/// (0.31 mm per pixel: most scratches are narrower than a pixel). Measured (mv12, seed 7):
/// ls: machined 5/5, scratches 0.08 mm deep and more 4/10, shallower 8/50, 26 reported;
/// cnn: 5/5, 3/10, 14/50, 19 reported; no false defects.
#[test]
fn steel_plate_features_against_their_truth() {
    let solvers = Solvers::load();
    let out = render_rig16(&SceneFile::load("steel-plate").unwrap(), 192);
    let truth = &out.defects.defects;
    let machined: Vec<usize> = (0..truth.len())
        .filter(|&i| truth[i].depth_mm >= 0.3)
        .collect();
    let seen = |i: &usize| truth[*i].depth_mm < 0.3 && truth[*i].area_px > 0;
    let deep: Vec<usize> = (0..truth.len())
        .filter(|i| seen(i) && truth[*i].depth_mm >= 0.08)
        .collect();
    let shallow: Vec<usize> = (0..truth.len())
        .filter(|i| seen(i) && truth[*i].depth_mm < 0.08)
        .collect();
    assert_eq!(
        (machined.len(), truth.len()),
        (5, 65),
        "two grooves, a ring, two dents; 60 scratches"
    );
    for (solver, name) in solvers.each() {
        let d = detect(&out, solver, Lighting::Near);
        let count = |set: &[usize]| set.iter().filter(|&&i| d.found[i]).count();
        eprintln!(
            "steel-plate {name} near: machined {}/{}, scratches 0.08 mm deep and more {}/{}, \
             shallower {}/{} | reported {} false {} precision {:.2}",
            count(&machined),
            machined.len(),
            count(&deep),
            deep.len(),
            count(&shallow),
            shallow.len(),
            d.reported,
            d.false_positives,
            d.precision()
        );
        assert_eq!(count(&machined), machined.len(), "{name}: {d:?}");
        assert!(count(&deep) * 4 >= deep.len(), "{name}: {d:?}");
        assert!(d.precision() >= 0.9, "{name}: {d:?}");
    }
}

/// `defect-lathe`: dents, scratches and bumps carved into a brushed aluminium turned part,
/// by least squares and the CNN under near lighting at 192 px (0.31 mm per pixel), with
/// the default detrending (6 px) and a finer one (3 px). Measured (mv12, seed 7), found of
/// dents 0.05/0.1/0.2 mm, scratches, bumps 0.05/0.1 mm, reported, false: 6 px: ls 000 010
/// 01, 6, 4; cnn the same, 4, 2. 3 px: ls 111 111 01, 35, 20; cnn 001 111 01, 8, 3. On a
/// part this curved the 6 px quadric leaves a relief spread (0.05-0.18 mm) as deep as the
/// defects; the finer detrend finds them, and least squares' noisier normals on brushed
/// metal then report many false ones.
#[test]
fn defects_on_a_turned_part_against_their_truth() {
    let solvers = Solvers::load();
    let out = render_rig16(&SceneFile::load("defect-lathe").unwrap(), 192);
    let truth = &out.defects.defects;
    let kinds: Vec<&str> = truth.iter().map(|d| d.kind).collect();
    assert_eq!(
        kinds,
        [
            "dent", "dent", "dent", "scratch", "scratch", "scratch", "bump", "bump"
        ]
    );
    assert!(
        truth.iter().all(|d| d.area_px > 10),
        "every defect in view: {truth:?}"
    );
    for (solver, name) in solvers.each() {
        for detrend in [6.0, 3.0] {
            let options = InspectOptions {
                detrend_sigma_px: detrend,
                ..InspectOptions::default()
            };
            let d = detect_with(&out, solver, Lighting::Near, &options);
            let row = |r: std::ops::Range<usize>| -> String {
                r.map(|i| if d.found[i] { '1' } else { '0' }).collect()
            };
            eprintln!(
                "defect-lathe {name} near, detrend {detrend} px: dents 0.05/0.1/0.2 {} scratches {} \
                 bumps 0.05/0.1 {} | reported {} false {} precision {:.2}",
                row(0..3),
                row(3..6),
                row(6..8),
                d.reported,
                d.false_positives,
                d.precision()
            );
            if detrend == 3.0 && name == "cnn" {
                for i in [2, 3, 4, 5] {
                    assert!(d.found[i], "cnn, 3 px: defect {i} missed: {d:?}");
                }
                assert!(d.precision() >= 0.5, "{d:?}");
            }
            if detrend == 3.0 && name == "ls" {
                assert!(d.found.iter().filter(|f| **f).count() >= 6, "{d:?}");
            }
        }
    }
}

/// Measured (96 px, mv12, seed 7, near lighting, the centre half of the disc): albedo
/// spread 0.30 % (ls) and 3.1 % (cnn, the shipped width-32 model) of its mean; mean
/// curvature x R 1.00 (ls), 1.19 (cnn): the curvature is only as good as the normals.
#[test]
fn albedo_and_curvature_of_a_matte_sphere_match_the_truth() {
    let out = render_rig16(&SceneFile::load("lambertian-sphere").unwrap(), 96);
    let stack = &out.stack;
    let solvers = Solvers::load();
    let mut means = Vec::new();
    // Per solver: the albedo's relative spread and the |H R - 1| it may reach.
    let limits = [(0.02, 0.15), (0.05, 0.35)];
    for ((solver, _), (spread, curvature)) in solvers.each().into_iter().zip(limits) {
        let rec = nearfield::reconstruct(solver, stack, &Options::default()).unwrap();
        let ins = inspect::inspect_reconstruction(stack, &rec, &InspectOptions::default()).unwrap();
        // The centre half of the disc (radius 25 mm): slopes moderate, lit by every LED.
        let depth = out.depth_along_axis();
        let camera = &stack.rig.as_ref().unwrap().camera;
        let central: Vec<(usize, usize)> = stack
            .mask
            .indexed_iter()
            .filter(|(_, m)| **m)
            .map(|(i, _)| i)
            .filter(|&(y, x)| {
                let p = camera.point(y as f64, x as f64, f64::from(depth[[y, x]]));
                p[0].hypot(p[1]) < 12.5
            })
            .collect();
        let grey: Vec<f64> = central
            .iter()
            .map(|&(y, x)| {
                (0..3)
                    .map(|c| f64::from(ins.albedo[[y, x, c]]))
                    .sum::<f64>()
                    / 3.0
            })
            .collect();
        let mean = grey.iter().sum::<f64>() / grey.len() as f64;
        let sd = (grey.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / grey.len() as f64).sqrt();
        let h = central
            .iter()
            .map(|&(y, x)| f64::from(ins.curvature[[y, x, 0]]))
            .sum::<f64>()
            / central.len() as f64;
        eprintln!(
            "{}: albedo {mean:.4} +- {:.2} %, mean curvature x R {:.3}, {} defects",
            solver.kind(),
            100.0 * sd / mean,
            h * 25.0,
            ins.defects.defects.len()
        );
        assert!(
            sd / mean < spread,
            "{}: albedo varies {sd} of {mean}",
            solver.kind()
        );
        assert!(
            (h * 25.0 - 1.0).abs() < curvature,
            "{}: H R = {}",
            solver.kind(),
            h * 25.0
        );
        assert!(
            ins.defects.defects.is_empty(),
            "a clean sphere has no defects"
        );
        assert_eq!(ins.summary.length_unit, "mm");
        means.push(mean);
    }
    // The CNN path's albedo (fitted to its normals) agrees with least squares' own.
    assert!((means[1] / means[0] - 1.0).abs() < 0.06, "{means:?}");
}

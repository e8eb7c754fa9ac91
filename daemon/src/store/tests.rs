//! Tests of the store: atomic folders, restart, crash recovery, path safety.

use ndarray::{Array2, Array3};

use super::*;
use crate::record::{CaptureRequest, CaptureState, FailureKind, Trigger};

fn stack() -> Stack {
    let q = 3;
    Stack {
        names: (0..q).map(|k| format!("{:03}.png", k + 1)).collect(),
        frames: (0..q)
            .map(|k| {
                Array3::from_shape_fn((4, 5, 3), |(y, x, c)| ((k + y + x + c) % 5) as f32 / 5.0)
            })
            .collect(),
        lights: vec![[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8]],
        intensities: vec![[1.0; 3]; q],
        mask: Array2::from_shape_fn((4, 5), |(y, _)| y > 0),
        dark: Some(Array3::from_elem((4, 5, 3), 0.02)),
        rig: None,
    }
}

fn normals() -> NormalMap {
    let mut n = Array3::zeros((4, 5, 3));
    n.slice_mut(ndarray::s![.., .., 2]).fill(1.0);
    n
}

/// A capture taken through every state to done, as the scheduler does.
fn finished(store: &Store, tag: &str) -> CaptureMeta {
    let req = CaptureRequest {
        tag: Some(tag.into()),
        ..Default::default()
    };
    let mut m = store.create(req, Trigger::Http).unwrap();
    m.state = CaptureState::Capturing;
    store.save(&m).unwrap();
    m.state = CaptureState::Captured;
    store.save(&m).unwrap();
    store
        .write_stack(&mut m, &stack(), Some(&normals()), None)
        .unwrap();
    m.state = CaptureState::Reconstructing;
    store.save(&m).unwrap();
    store
        .write_outputs(&mut m, &normals(), &stack().mask, None, None)
        .unwrap();
    m.state = CaptureState::Done;
    store.save(&m).unwrap();
    m
}

#[test]
fn restart_keeps_every_finished_capture() {
    let d = tempfile::tempdir().unwrap();
    let ids: Vec<CaptureId> = {
        let (store, report) = Store::open(d.path()).unwrap();
        assert!(report.is_clean());
        (0..3)
            .map(|k| finished(&store, &format!("t{k}")).id)
            .collect()
    };
    let (store, report) = Store::open(d.path()).unwrap();
    assert!(report.is_clean(), "{report:?}");
    for id in &ids {
        let m = store.get(id).unwrap();
        assert_eq!(m.state, CaptureState::Done);
        assert_eq!(m.stack.unwrap().frames, 3);
        let n = rig_diligent::npy::read_normals(&store.file(id, NORMAL_NPY).unwrap()).unwrap();
        assert_eq!(n, normals());
        let gt = store.file(id, GROUND_TRUTH_NPY).unwrap();
        assert!(gt.ends_with("ground-truth/normal.npy"));
        // The folder is a DiLiGenT folder that the field's tools (and ours) read.
        let s = rig_diligent::read_folder(&store.folder(id).unwrap().unwrap()).unwrap();
        assert_eq!(s.names, stack().names);
        assert!(s.dark.is_some());
        let on_disk: CaptureMeta =
            serde_json::from_slice(&fs::read(store.file(id, META_FILE).unwrap()).unwrap()).unwrap();
        assert_eq!(on_disk, m);
    }
    let page = store.list(&ListQuery::default()).unwrap();
    assert_eq!(page.items.len(), 3);
    let tagged = store
        .list(&ListQuery {
            tag: Some("t1".into()),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(tagged.items.len(), 1);
    assert_eq!(tagged.items[0].id, ids[1]);
}

#[test]
fn capture_killed_mid_write_is_reported_failed_and_not_served() {
    let d = tempfile::tempdir().unwrap();
    let (a, b, c, done) = {
        let (store, _) = Store::open(d.path()).unwrap();
        let done = finished(&store, "ok").id;
        // a: killed while capturing; its stack was half-written under tmp/.
        let mut a = store
            .create(CaptureRequest::default(), Trigger::Http)
            .unwrap();
        a.state = CaptureState::Capturing;
        store.save(&a).unwrap();
        let half = d.path().join("tmp").join(format!("{}.stack.1.1", a.id));
        fs::create_dir_all(&half).unwrap();
        fs::write(half.join("001.png"), b"\x89PNG half").unwrap();
        // b: killed while reconstructing; normal.npy renamed in, meta.json not yet replaced.
        let mut b = store
            .create(CaptureRequest::default(), Trigger::Http)
            .unwrap();
        b.state = CaptureState::Captured;
        store.write_stack(&mut b, &stack(), None, None).unwrap();
        b.state = CaptureState::Reconstructing;
        store.save(&b).unwrap();
        let dir = store.folder(&b.id).unwrap().unwrap();
        fs::write(dir.join(NORMAL_NPY), b"half a normal map").unwrap();
        fs::write(dir.join(".meta.json.tmp"), b"{").unwrap();
        // c: killed after its final meta.json, before the catalogue row: it did finish.
        let mut c = store
            .create(CaptureRequest::default(), Trigger::Http)
            .unwrap();
        store.write_stack(&mut c, &stack(), None, None).unwrap();
        c.state = CaptureState::Reconstructing;
        store.save(&c).unwrap();
        store
            .write_outputs(&mut c, &normals(), &stack().mask, None, None)
            .unwrap();
        let mut c_done = c.clone();
        c_done.state = CaptureState::Done;
        let c_dir = store.folder(&c.id).unwrap().unwrap();
        atomic::replace_file(&c_dir, META_FILE, &meta_json(&c_done).unwrap()).unwrap();
        (a.id, b.id, c.id, done)
    };
    let (store, report) = Store::open(d.path()).unwrap();
    assert_eq!(report.temporary_removed, 1);
    let mut interrupted = report.interrupted.clone();
    interrupted.sort();
    let mut expected = vec![a.clone(), b.clone()];
    expected.sort();
    assert_eq!(interrupted, expected);
    assert_eq!(report.completed, vec![c.clone()]);
    assert_eq!(fs::read_dir(d.path().join("tmp")).unwrap().count(), 0);

    let ma = store.get(&a).unwrap();
    assert_eq!(ma.state, CaptureState::Failed);
    let err = ma.error.unwrap();
    assert_eq!(err.kind, FailureKind::Interrupted);
    assert!(err.message.contains("capturing"), "{}", err.message);
    assert!(store.folder(&a).unwrap().is_none());

    let mb = store.get(&b).unwrap();
    assert_eq!(mb.state, CaptureState::Failed);
    assert!(matches!(
        store.file(&b, NORMAL_NPY),
        Err(Error::NoSuchFile { .. })
    ));
    let dir = store.folder(&b).unwrap().unwrap();
    assert!(
        !dir.join(NORMAL_NPY).exists(),
        "the half-written output is gone"
    );
    assert!(!dir.join(".meta.json.tmp").exists());
    // The frames were complete, so they stay available.
    assert!(store.file(&b, "001.png").unwrap().is_file());
    let on_disk: CaptureMeta =
        serde_json::from_slice(&fs::read(dir.join(META_FILE)).unwrap()).unwrap();
    assert_eq!(on_disk.state, CaptureState::Failed);

    let mc = store.get(&c).unwrap();
    assert_eq!(mc.state, CaptureState::Done);
    assert!(store.file(&c, NORMAL_NPY).unwrap().is_file());
    assert_eq!(store.get(&done).unwrap().state, CaptureState::Done);

    // A second start finds nothing more to do.
    drop(store);
    let (_, again) = Store::open(d.path()).unwrap();
    assert!(again.is_clean(), "{again:?}");
}

#[test]
fn folders_missing_from_the_catalogue_are_indexed_again() {
    let d = tempfile::tempdir().unwrap();
    let ids: Vec<CaptureId> = {
        let (store, _) = Store::open(d.path()).unwrap();
        (0..2)
            .map(|k| finished(&store, &format!("r{k}")).id)
            .collect()
    };
    for f in [
        "catalog.sqlite3",
        "catalog.sqlite3-wal",
        "catalog.sqlite3-shm",
    ] {
        let _ = fs::remove_file(d.path().join(f));
    }
    fs::create_dir(d.path().join("captures").join("not a capture")).unwrap();
    let (store, report) = Store::open(d.path()).unwrap();
    let mut re = report.reindexed.clone();
    re.sort();
    let mut want = ids.clone();
    want.sort();
    assert_eq!(re, want);
    assert_eq!(report.skipped.len(), 1);
    for id in &ids {
        assert_eq!(store.get(id).unwrap().state, CaptureState::Done);
    }
    assert_eq!(
        store
            .list(&ListQuery {
                tag: Some("r0".into()),
                ..Default::default()
            })
            .unwrap()
            .items
            .len(),
        1
    );
}

#[test]
fn a_done_capture_whose_folder_went_is_failed() {
    let d = tempfile::tempdir().unwrap();
    let id = {
        let (store, _) = Store::open(d.path()).unwrap();
        finished(&store, "gone").id
    };
    fs::remove_dir_all(d.path().join("captures").join(id.as_str())).unwrap();
    let (store, report) = Store::open(d.path()).unwrap();
    assert_eq!(report.missing, vec![id.clone()]);
    let m = store.get(&id).unwrap();
    assert_eq!(m.state, CaptureState::Failed);
    assert!(m.files.is_empty());
}

#[test]
fn path_escapes_are_rejected() {
    let d = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(d.path()).unwrap();
    let m = finished(&store, "safe");
    for name in [
        "../../catalog.sqlite3",
        "/etc/passwd",
        "../lock",
        "ground-truth/../../../lock",
        "",
        ".meta.json.tmp",
    ] {
        assert!(
            matches!(store.file(&m.id, name), Err(Error::NoSuchFile { .. })),
            "{name:?} was resolved"
        );
    }
    for id in ["..", "../captures", "a/b", ".", "%2e%2e"] {
        assert!(matches!(
            CaptureId::parse(id).map_err(Error::from),
            Err(Error::InvalidId(_))
        ));
    }
    // A folder named like a hidden file or traversal is never taken for a capture.
    fs::create_dir(d.path().join("captures").join(".x")).unwrap();
    drop(store);
    let (_, report) = Store::open(d.path()).unwrap();
    assert_eq!(report.skipped, vec![d.path().join("captures").join(".x")]);
}

#[test]
fn delete_removes_finished_and_refuses_active() {
    let d = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(d.path()).unwrap();
    let m = finished(&store, "del");
    let dir = store.folder(&m.id).unwrap().unwrap();
    store.delete(&m.id).unwrap();
    assert!(!dir.exists());
    assert!(matches!(store.get(&m.id), Err(Error::NotFound(_))));
    assert!(matches!(store.delete(&m.id), Err(Error::NotFound(_))));
    let q = store
        .create(CaptureRequest::default(), Trigger::Http)
        .unwrap();
    let e = store.delete(&q.id).unwrap_err();
    assert!(matches!(e, Error::Active(_, CaptureState::Queued)));
    assert!(e.to_string().contains("cancel it"), "{e}");
    assert_eq!(fs::read_dir(d.path().join("tmp")).unwrap().count(), 0);
}

#[test]
fn a_second_daemon_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let (_store, _) = Store::open(d.path()).unwrap();
    let e = Store::open(d.path()).unwrap_err();
    assert!(matches!(e, Error::Locked(_)), "{e}");
}

#[test]
fn a_failed_stack_write_leaves_nothing() {
    let d = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(d.path()).unwrap();
    let mut m = store
        .create(CaptureRequest::default(), Trigger::Http)
        .unwrap();
    let mut bad = stack();
    bad.lights.pop();
    assert!(matches!(
        store.write_stack(&mut m, &bad, None, None),
        Err(Error::Stack(_))
    ));
    assert!(store.folder(&m.id).unwrap().is_none());
    assert!(m.files.is_empty());
    assert_eq!(fs::read_dir(d.path().join("tmp")).unwrap().count(), 0);
}

#[test]
fn bad_rows_and_unreadable_folders_are_set_aside_and_the_store_opens() {
    let d = tempfile::tempdir().unwrap();
    let (a, b, c) = {
        let (store, _) = Store::open(d.path()).unwrap();
        (
            finished(&store, "a").id,
            finished(&store, "b").id,
            finished(&store, "c").id,
        )
    };
    // A garbled catalogue row (its folder is fine), and a folder whose meta.json is not JSON.
    let conn = rusqlite::Connection::open(d.path().join("catalog.sqlite3")).unwrap();
    conn.execute(
        "UPDATE captures SET meta = 'garbage' WHERE id = ?1",
        [a.as_str()],
    )
    .unwrap();
    drop(conn);
    let b_dir = d.path().join("captures").join(b.as_str());
    fs::write(b_dir.join(META_FILE), b"{ not json").unwrap();

    let (store, report) = Store::open(d.path()).unwrap();
    let what: Vec<&str> = report.quarantined.iter().map(|q| q.what.as_str()).collect();
    assert_eq!(report.quarantined.len(), 2, "{:?}", report.quarantined);
    assert!(what.contains(&a.as_str()), "{what:?}");
    assert!(what.iter().any(|w| w.ends_with(b.as_str())), "{what:?}");
    let qdir = d.path().join("quarantine");
    assert_eq!(
        fs::read_to_string(qdir.join(format!("{}.row.json", a.as_str()))).unwrap(),
        "garbage"
    );
    assert!(
        qdir.join(b.as_str()).join(META_FILE).exists(),
        "moved, not deleted"
    );
    let reason = fs::read_to_string(qdir.join(format!("{}.reason.txt", b.as_str()))).unwrap();
    assert!(reason.contains("meta.json does not parse"), "{reason}");
    // The bad row's folder was sound: the capture is indexed again; the others are intact.
    assert_eq!(report.reindexed, vec![a.clone()]);
    assert_eq!(store.get(&a).unwrap().state, CaptureState::Done);
    assert_eq!(store.get(&c).unwrap().state, CaptureState::Done);
    assert_eq!(store.list(&Default::default()).unwrap().items.len(), 3);
    // The row of the moved folder has lost its files (done became failed, storage).
    assert_eq!(store.get(&b).unwrap().state, CaptureState::Failed);
    drop(store);
    // Once set aside, the next start is clean.
    let (_, again) = Store::open(d.path()).unwrap();
    assert!(again.is_clean(), "{again:?}");
}

#[test]
fn a_record_that_would_not_read_back_is_refused_and_the_last_one_stays() {
    let d = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(d.path()).unwrap();
    let good = finished(&store, "nan");
    // JSON has no NaN: serde_json writes null, which a plain number refuses on reading.
    // Found by schemathesis through a near-field residual of a dark stack.
    let mut bad = good.clone();
    bad.quality.ground_truth = Some(GroundTruthError {
        pixels: 1,
        mean_deg: f64::NAN,
        median_deg: 0.0,
        under_10: 0.0,
        under_20: 0.0,
        depth_rms_mm: None,
        depth_shape_rms_mm: None,
        depth_offset_mm: None,
    });
    let e = store.save(&bad).unwrap_err();
    assert!(matches!(e, Error::Unrecordable { .. }), "{e:?}");
    assert!(e.to_string().contains("would not read back"), "{e}");
    // Neither the row nor meta.json changed, and both still read.
    assert_eq!(store.get(&good.id).unwrap(), good);
    drop(store);
    let (store, report) = Store::open(d.path()).unwrap();
    assert!(report.quarantined.is_empty(), "{report:?}");
    assert_eq!(store.get(&good.id).unwrap(), good);
}

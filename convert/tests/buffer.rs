//! Replay buffers: what they hold, statistics of exactly the data loaded, the content-hash cache
//! (hit, invalidated by a changed subset, damaged files rebuilt), and buffers from LeRobot data.

use fowm_catalog::{Catalog, Home};
use fowm_convert::lerobot::export::{export, ExportOptions};
use fowm_convert::{read_steps, BufferOptions, ReplayBuffer, Selection, StepOptions};

#[test]
fn a_subset_buffer_holds_its_transitions_and_only_its_statistics() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    let ids = crate::common::record(&home, "pick", "base", 2, 6, 0, false);
    let mut catalog = Catalog::open(&home).unwrap();
    catalog.create_subset("two", "task=pick").unwrap();
    crate::common::record(&home, "pick", "base", 1, 6, 50, true);
    let opts = BufferOptions::new(None);
    let (b, info) =
        ReplayBuffer::from_selection(&catalog, &Selection::Subset("two".into()), &opts).unwrap();
    assert!(!info.cache_hit && info.skipped.is_empty());
    assert_eq!(
        b.episodes.iter().map(|e| e.id.clone()).collect::<Vec<_>>(),
        ids
    );
    assert_eq!(
        (b.cameras.clone(), b.image_size, b.state_dim, b.action_dim),
        (vec!["front".to_string()], 84, 8, 4)
    );

    let mut total = 0;
    for (e, id) in ids.iter().enumerate() {
        let m = catalog.get(id).unwrap();
        let s = read_steps(
            id,
            &catalog.resolve_path(&m.meta.file),
            5.0,
            &StepOptions {
                image_size: Some(84),
                cameras: None,
            },
        )
        .unwrap();
        assert!(
            s.has_final_observation(),
            "recorded episodes end with the observation after the last action"
        );
        let span = &b.episodes[e];
        assert_eq!(
            (span.steps, span.step_start, span.obs_start),
            (s.steps(), total, total + e)
        );
        for k in 0..s.steps() {
            let i = span.step_start + k;
            assert_eq!(b.obs_of(i), span.obs_start + k);
            assert_eq!(b.action(i), s.action(k));
            assert_eq!(b.rewards[i], s.rewards[k]);
            assert_eq!(
                b.dones[i],
                k + 1 == s.steps(),
                "done on each episode's last transition only"
            );
            // An episode the detector ended with a success ends in a terminal state (the
            // task is done; no data follows it); every other transition bootstraps.
            let terminal = k + 1 == s.steps() && s.successes[k];
            assert_eq!(b.masks[i], if terminal { 0.0 } else { 1.0 });
        }
        for o in 0..=s.steps() {
            assert_eq!(b.state(span.obs_start + o), s.state(o));
            // CHW in the buffer, HWC in the episode: pixel (x=5, y=7), channel 2.
            let hwc = s.image(0, o)[(7 * 84 + 5) * 3 + 2];
            assert_eq!(
                b.image(0, span.obs_start + o)[2 * 84 * 84 + 7 * 84 + 5],
                hwc
            );
        }
        total += s.steps();
    }
    assert_eq!(b.transitions(), total);

    // Statistics: of these observations, not of the catalog's three episodes.
    let st = b.stats.as_ref().unwrap();
    let n = b.observations();
    let mean_x: f64 = (0..n).map(|o| b.state(o)[0] as f64).sum::<f64>() / n as f64;
    assert!((st.state.mean[0] - mean_x).abs() < 1e-6);
    assert_eq!(st.state.count as usize, n);
    let (all, _) =
        ReplayBuffer::from_selection(&catalog, &Selection::Query("task=pick".into()), &opts)
            .unwrap();
    assert_eq!(all.episodes.len(), 3);
    assert_ne!(
        all.stats.as_ref().unwrap().action.mean,
        st.action.mean,
        "the superset's statistics differ"
    );

    // The online buffer beside it: same layout, filled episode by episode.
    let mut online = b.empty_like();
    assert_eq!(online.transitions(), 0);
    let m = catalog.get(&ids[0]).unwrap();
    let s = read_steps(
        &ids[0],
        &catalog.resolve_path(&m.meta.file),
        5.0,
        &StepOptions {
            image_size: Some(84),
            cameras: None,
        },
    )
    .unwrap();
    online.push_episode(&s).unwrap();
    assert_eq!(online.transitions(), s.steps());
}

#[test]
fn asking_for_larger_images_than_recorded_is_a_wrong_option_not_a_damaged_file() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    let ids = crate::common::record(&home, "pick", "base", 1, 3, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let m = catalog.get(&ids[0]).unwrap();
    let err = read_steps(
        &ids[0],
        &catalog.resolve_path(&m.meta.file),
        5.0,
        &StepOptions {
            image_size: Some(4096),
            cameras: None,
        },
    )
    .unwrap_err();
    assert!(
        matches!(err, fowm_convert::ConvertError::Options(_)),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("camera front recorded")
            && text.contains("images, smaller than the 4096x4096 asked for")
            && text.contains("ask for at most")
            && !text.contains("damaged"),
        "{text}"
    );
}

#[test]
fn the_cache_is_hit_again_and_never_stale() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "reach", "base", 2, 5, 0, false);
    let mut catalog = Catalog::open(&home).unwrap();
    catalog.create_subset("base", "task=reach").unwrap();
    let sel = Selection::Subset("base".into());
    let opts = BufferOptions::new(Some(tmp.path().join("cache")));
    let (a, ia) = ReplayBuffer::from_selection(&catalog, &sel, &opts).unwrap();
    assert!(!ia.cache_hit);
    let file = ia.cache_file.clone().unwrap();
    assert!(file.exists());
    let (b, ib) = ReplayBuffer::from_selection(&catalog, &sel, &opts).unwrap();
    assert!(ib.cache_hit, "{ib:?}");
    assert_same(&a, &b);
    assert!(
        ib.seconds < ia.seconds,
        "a hit ({} s) is quicker than a build ({} s)",
        ib.seconds,
        ia.seconds
    );

    // Another image size is another buffer.
    let small = BufferOptions {
        image_size: 32,
        ..opts.clone()
    };
    let (c, ic) = ReplayBuffer::from_selection(&catalog, &sel, &small).unwrap();
    assert!(!ic.cache_hit && c.image_size == 32);

    // The subset changes: its hash changes, so the old cache file is not used.
    crate::common::record(&home, "reach", "base", 1, 5, 9, false);
    catalog.refresh_subset("base", false).unwrap();
    let (d, id) = ReplayBuffer::from_selection(&catalog, &sel, &opts).unwrap();
    assert!(!id.cache_hit);
    assert_eq!(d.episodes.len(), 3);
    assert_ne!(d.content_hash, a.content_hash);

    // A damaged cache file is rebuilt, and the load says so.
    let f = id.cache_file.unwrap();
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() - 10]).unwrap();
    let (e, ie) = ReplayBuffer::from_selection(&catalog, &sel, &opts).unwrap();
    assert!(!ie.cache_hit);
    assert!(
        ie.cache_note.as_deref().unwrap_or("").contains("cut short"),
        "{ie:?}"
    );
    assert_same(&e, &d);
    assert!(
        ReplayBuffer::from_selection(&catalog, &sel, &opts)
            .unwrap()
            .1
            .cache_hit
    );
}

#[test]
fn a_lerobot_dataset_gives_the_same_transitions() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "kitchen", "base", 2, 5, 1, false);
    let catalog = Catalog::open(&home).unwrap();
    let sel = Selection::Query("task=kitchen".into());
    let ds = tmp.path().join("ds");
    export(&catalog, &sel, &ExportOptions::new(&ds), &mut |_, _| {}).unwrap();
    let opts = BufferOptions::new(Some(tmp.path().join("cache")));
    let (ours, _) = ReplayBuffer::from_selection(&catalog, &sel, &opts).unwrap();
    let (theirs, info) = ReplayBuffer::from_lerobot(&ds, &opts).unwrap();
    assert_eq!(theirs.cameras, vec!["front".to_string(), "top".to_string()]);
    assert_eq!(
        info.truncated.len(),
        2,
        "a dataset's last row has no next observation"
    );
    for (eo, et) in ours.episodes.iter().zip(&theirs.episodes) {
        assert_eq!(et.steps, eo.steps - 1);
        for k in 0..et.steps {
            assert_eq!(
                ours.action(eo.step_start + k),
                theirs.action(et.step_start + k)
            );
            assert_eq!(
                ours.rewards[eo.step_start + k],
                theirs.rewards[et.step_start + k]
            );
            for o in [k, k + 1] {
                assert_eq!(ours.state(eo.obs_start + o), theirs.state(et.obs_start + o));
                for c in 0..2 {
                    assert_eq!(
                        ours.image(c, eo.obs_start + o),
                        theirs.image(c, et.obs_start + o)
                    );
                }
            }
        }
    }
    assert!(ReplayBuffer::from_lerobot(&ds, &opts).unwrap().1.cache_hit);
}

/// Field by field, so a failure names the field instead of printing megabytes of pixels.
fn assert_same(a: &ReplayBuffer, b: &ReplayBuffer) {
    assert!(a.images == b.images, "images differ");
    assert!(a.states == b.states, "states differ");
    assert!(a.actions == b.actions, "actions differ");
    assert!(
        a.rewards == b.rewards && a.dones == b.dones && a.masks == b.masks,
        "rewards, dones or masks differ"
    );
    assert_eq!(a.episodes, b.episodes);
    assert_eq!((a.state_dim, a.env_dim), (b.state_dim, b.env_dim));
    assert_eq!(a.stats, b.stats);
    assert_eq!(a.content_hash, b.content_hash);
    assert_eq!(
        (&a.cameras, a.image_size, a.state_dim, a.action_dim, a.fps),
        (&b.cameras, b.image_size, b.state_dim, b.action_dim, b.fps)
    );
}

#[test]
fn splitting_off_episodes_gives_the_buffers_of_each_part() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    let ids = crate::common::record(&home, "pick", "base", 3, 6, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let opts = BufferOptions::new(None);
    let load = |q: &str| {
        ReplayBuffer::from_selection(&catalog, &Selection::Query(q.into()), &opts)
            .unwrap()
            .0
    };
    let mut all = load("task=pick");
    let hash = all.content_hash.clone();
    let held = all.split_off(|id| id == ids[1]);
    let mut one = load(&format!("id={}", ids[1]));
    let mut rest = load(&format!("task=pick -id={}", ids[1]));
    // Each part keeps the hash of the data loaded (the split is a function of the ids).
    one.content_hash = hash.clone();
    rest.content_hash = hash;
    assert_same(&held, &one);
    assert_same(&all, &rest);
    assert_eq!(
        all.episodes.iter().map(|e| &e.id).collect::<Vec<_>>(),
        [&ids[0], &ids[2]],
        "the rest keeps its order"
    );
}

#[test]
fn the_environment_state_round_trips_record_catalog_lerobot_buffer() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "pick", "base", 2, 6, 3, false);
    let catalog = Catalog::open(&home).unwrap();
    let sel = Selection::Query("task=pick".into());
    let env = BufferOptions {
        env_state: true,
        ..BufferOptions::new(Some(tmp.path().join("cache")))
    };
    // Recorded: 8 proprioceptive values, then the pick detector's 4 (object x, y, z, seen).
    let (ours, _) = ReplayBuffer::from_selection(&catalog, &sel, &env).unwrap();
    assert_eq!((ours.state_dim, ours.env_dim), (12, 4));
    // The cache keeps the layout, and a load without the environment state is another entry.
    let (again, info) = ReplayBuffer::from_selection(&catalog, &sel, &env).unwrap();
    assert!(info.cache_hit);
    assert_same(&again, &ours);
    assert_eq!(again.env_dim, 4);
    let (plain, _) =
        ReplayBuffer::from_selection(&catalog, &sel, &BufferOptions::new(None)).unwrap();
    assert_eq!((plain.state_dim, plain.env_dim), (8, 0));
    for o in 0..ours.observations() {
        assert_eq!(&ours.state(o)[..8], plain.state(o));
        let e = &ours.state(o)[8..];
        assert!(e[3] == 0.0 || e[3] == 1.0, "a seen flag: {e:?}");
        if e[3] == 1.0 {
            // On the sim's table, within the arm's reach, at or above the table top.
            assert!(e[0] > 100.0 && e[0] < 700.0 && e[1].abs() < 400.0, "{e:?}");
            assert!(e[2] > fowm_sim::scene::TABLE_Z - 5.0, "{e:?}");
        }
    }
    assert!(
        (0..ours.observations()).any(|o| ours.state(o)[11] == 1.0),
        "the object is seen somewhere"
    );

    // Exported as LeRobot's observation.environment_state, with its names.
    let ds = tmp.path().join("ds");
    export(&catalog, &sel, &ExportOptions::new(&ds), &mut |_, _| {}).unwrap();
    let info: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("meta/info.json")).unwrap()).unwrap();
    let f = &info["features"]["observation.environment_state"];
    assert_eq!(f["shape"], serde_json::json!([4]));
    assert_eq!(
        f["names"],
        serde_json::json!(["object_x_mm", "object_y_mm", "object_z_mm", "object_seen"])
    );
    let (theirs, _) = ReplayBuffer::from_lerobot(&ds, &env).unwrap();
    assert_eq!((theirs.state_dim, theirs.env_dim), (12, 4));
    for (eo, et) in ours.episodes.iter().zip(&theirs.episodes) {
        for o in 0..=et.steps {
            assert_eq!(ours.state(eo.obs_start + o), theirs.state(et.obs_start + o));
        }
    }

    // Imported into another catalog, the episodes carry it again.
    let other = Home::new(tmp.path().join("other"));
    let mut cat2 = Catalog::create(&other).unwrap();
    fowm_convert::lerobot::import::import(
        &mut cat2,
        &ds,
        &fowm_convert::lerobot::import::ImportOptions {
            source: fowm_schemas::Source::Bc,
            task: "pick".into(),
            variant: "base".into(),
            operator: None,
        },
    )
    .unwrap();
    let (back, _) = ReplayBuffer::from_selection(&cat2, &sel, &env).unwrap();
    assert_eq!((back.state_dim, back.env_dim), (12, 4));
    for (eb, et) in back.episodes.iter().zip(&theirs.episodes) {
        for o in 0..et.steps {
            assert_eq!(back.state(eb.obs_start + o), theirs.state(et.obs_start + o));
        }
    }

    // An episode without one (recorded before environment states were) is refused by name.
    let id = &ours.episodes[0].id;
    let m = catalog.get(id).unwrap();
    let mut old = read_steps(
        id,
        &catalog.resolve_path(&m.meta.file),
        5.0,
        &StepOptions::default(),
    )
    .unwrap();
    assert_eq!(old.env_dim(), 4);
    old.env_names.clear();
    old.env_states.clear();
    let e = ours
        .empty_like()
        .push_episode(&old)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(id.as_str()) && e.contains("no environment state"),
        "{e}"
    );
}

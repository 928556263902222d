//! The PostgreSQL engine against a real server (a throwaway cluster,
//! `teleop_testkit::Postgres`): sessions resume bit for bit for every method,
//! through snapshots; bad connections are one-line errors without the
//! password; a foreign or newer database is refused and left unchanged.
#![cfg(feature = "postgres")]
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use conformal::MethodKind;
use teleop_model::{ControllerConfig, QuantileController};
use teleop_session::SessionSettings;
use teleop_store::{Durability, Error, ModelHandle, Store};
use teleop_testkit::Postgres;

const PASSWORD: &str = "s3cret-pw";

/// A server with the role `teleop` (password [`PASSWORD`]) owning `calib`.
fn server(what: &str) -> Option<Postgres> {
    let pg = teleop_testkit::postgres(what)?;
    pg.psql(
        "postgres",
        &format!("CREATE ROLE teleop LOGIN PASSWORD '{PASSWORD}'"),
    )
    .unwrap();
    pg.psql("postgres", "CREATE DATABASE calib OWNER teleop")
        .unwrap();
    Some(pg)
}

/// A fresh paper-sized controller of `seed`, saved in `dir`.
fn controller(dir: &std::path::Path, seed: u64) -> ModelHandle {
    let file = dir.join("net.safetensors");
    QuantileController::init(ControllerConfig::PAPER_7DOF, seed)
        .unwrap()
        .save(&file)
        .unwrap();
    ModelHandle::load(&file).unwrap()
}

fn sample(k: u64) -> ([f64; 7], [f64; 2], [f64; 7]) {
    let f = |i: u64| ((k * 13 + i) as f64 * 0.37).sin();
    (
        std::array::from_fn(|i| f(i as u64) * 0.5),
        [f(20), f(21)],
        // Some intended actions are exactly -0.0: the sign must come back.
        std::array::from_fn(|i| {
            if k.is_multiple_of(7) {
                -0.0
            } else {
                f(30 + i as u64) * 0.01
            }
        }),
    )
}

#[test]
fn every_method_resumes_bit_for_bit_from_postgres() {
    let Some(pg) = server("the PostgreSQL engine") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let model = controller(dir.path(), 3);
    let url = pg.url("teleop", Some(PASSWORD), "calib");
    for (i, method) in MethodKind::ALL.into_iter().enumerate() {
        let settings = SessionSettings::new()
            .method(method.spec())
            .check()
            .unwrap();
        let user = format!("user-{i}");
        let (id, live) = {
            let mut store = Store::connect(&url.parse().unwrap(), Durability::Normal)
                .unwrap()
                .with_snapshot_every(40);
            let (id, mut s) = store.open_session(&user, &model, settings.clone()).unwrap();
            for k in 0..150 {
                let (state, input, truth) = sample(k);
                s.decide(&state, &input).unwrap();
                s.feedback(&truth).unwrap();
                store.commit_step(id, &s).unwrap();
            }
            (id, s)
        };
        // Another connection, as another process would open it.
        let mut store = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
        let resumed = store.resume(id, &model).unwrap();
        assert_eq!(resumed.steps(), 150, "{method:?}");
        assert_eq!(
            serde_json::to_string(&resumed.calibrator().state()).unwrap(),
            serde_json::to_string(&live.calibrator().state()).unwrap(),
            "{method:?}"
        );
        // Opening the same user's session again resumes it too.
        let (again, s) = store.open_session(&user, &model, settings).unwrap();
        assert_eq!((again, s.steps()), (id, 150));
        assert_eq!(store.info(id).unwrap().steps, 150);
    }
    let mut store = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
    assert_eq!(store.sessions().unwrap().len(), MethodKind::ALL.len());
    // A step committed twice is refused, not applied twice.
    let (id, mut s) = store
        .open_session("twice", &model, SessionSettings::new().check().unwrap())
        .unwrap();
    let (state, input, truth) = sample(1);
    s.decide(&state, &input).unwrap();
    s.feedback(&truth).unwrap();
    store.commit_step(id, &s).unwrap();
    assert!(matches!(
        store.commit_step(id, &s),
        Err(Error::Postgres { .. })
    ));
    assert_eq!(store.info(id).unwrap().steps, 1);
}

#[test]
fn bad_connections_are_one_line_errors_that_never_show_the_password() {
    let Some(pg) = server("the PostgreSQL engine's connection errors") else {
        return;
    };
    let port = pg.port();
    let cases = [
        (
            format!("postgres://teleop:{PASSWORD}x@127.0.0.1:{port}/calib"),
            "password",
        ),
        (
            format!("postgres://teleop:{PASSWORD}@127.0.0.1:{port}/absent"),
            "absent",
        ),
        // A port nobody listens on (the server's, plus one, is as good as any).
        (
            format!("postgres://teleop:{PASSWORD}@127.0.0.1:{}/calib", port + 1),
            &format!("127.0.0.1:{}", port + 1),
        ),
        (
            "postgres://teleop@127.0.0.1:notaport/calib".to_string(),
            "invalid value for option `port`",
        ),
    ];
    for (url, needle) in &cases {
        let err = Store::connect(&url.parse().unwrap(), Durability::Normal)
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{url}: {err}");
        assert!(!err.contains(PASSWORD), "{err}");
        assert!(!err.contains('\n'), "one line: {err}");
    }
}

#[test]
fn a_foreign_or_newer_database_is_refused_and_left_unchanged() {
    let Some(pg) = server("the PostgreSQL engine's schema check") else {
        return;
    };
    for db in ["other_app", "newer"] {
        pg.psql("postgres", &format!("CREATE DATABASE {db} OWNER teleop"))
            .unwrap();
    }
    pg.psql(
        "other_app",
        "CREATE TABLE steps (x INTEGER); INSERT INTO steps VALUES (1)",
    )
    .unwrap();
    let url = |db| pg.url("teleop", Some(PASSWORD), db);
    assert!(matches!(
        Store::connect(&url("other_app").parse().unwrap(), Durability::Normal),
        Err(Error::ForeignDatabase { .. })
    ));
    let tables = "SELECT string_agg(table_name, ',' ORDER BY table_name) FROM information_schema.tables WHERE table_schema = 'public'";
    assert_eq!(pg.psql("other_app", tables).unwrap(), "steps");
    // A database of ours at a later version than this build's.
    drop(Store::connect(&url("newer").parse().unwrap(), Durability::Normal).unwrap());
    pg.psql("newer", "UPDATE cteleop_schema SET version = version + 1")
        .unwrap();
    let before = pg.psql("newer", tables).unwrap();
    assert!(matches!(
        Store::connect(&url("newer").parse().unwrap(), Durability::Normal),
        Err(Error::SchemaVersion { .. })
    ));
    assert_eq!(pg.psql("newer", tables).unwrap(), before);
}

#[test]
fn a_session_has_one_owner_and_is_free_within_two_seconds_of_its_death() {
    let Some(pg) = server("the PostgreSQL engine's leases") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let model = controller(dir.path(), 3);
    let url = pg.url("teleop", Some(PASSWORD), "calib");
    let settings = SessionSettings::new().check().unwrap();
    let step = |store: &mut Store, id, s: &mut teleop_store::Session, k| {
        let (state, input, truth) = sample(k);
        s.decide(&state, &input).unwrap();
        s.feedback(&truth).unwrap();
        store.commit_step(id, s)
    };
    let mut a = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
    let (id, mut sa) = a.open_session("ann", &model, settings.clone()).unwrap();
    step(&mut a, id, &mut sa, 0).unwrap();
    // A second store is refused while the first lives, with a retry hint.
    let mut b = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
    match b.open_session("ann", &model, settings.clone()) {
        Err(Error::SessionElsewhere {
            id: got,
            owner,
            retry_after_ms,
        }) => {
            assert_eq!((got, owner.as_str()), (id, a.owner().unwrap()));
            assert!(retry_after_ms <= 1500, "{retry_after_ms}");
        }
        other => panic!("expected session_elsewhere, got {other:?}"),
    }
    // Given up on drop: free at once.
    drop(a);
    let (_, mut sb) = b.open_session("ann", &model, settings.clone()).unwrap();
    assert_eq!(sb.steps(), 1);
    step(&mut b, id, &mut sb, 1).unwrap();
    // An owner that dies without giving up (its connection left open, as a
    // hung or cut-off process's): the session is free once its lease expires.
    let t = std::time::Instant::now();
    std::mem::forget(b);
    let mut c = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
    let mut sc = loop {
        match c.open_session("ann", &model, settings.clone()) {
            Ok((_, s)) => break s,
            Err(Error::SessionElsewhere { retry_after_ms, .. }) => {
                std::thread::sleep(std::time::Duration::from_millis(
                    retry_after_ms.clamp(10, 200),
                ));
            }
            Err(e) => panic!("{e}"),
        }
        assert!(
            t.elapsed() < std::time::Duration::from_secs(5),
            "never freed"
        );
    };
    let freed = t.elapsed();
    eprintln!("a dead owner's session was free after {freed:?}");
    assert!(freed <= std::time::Duration::from_secs(2), "{freed:?}");
    assert_eq!(sc.steps(), 2, "nothing acknowledged was lost");
    // A former owner whose lease was taken writes nothing (fencing): a store
    // with a short lease loses it to another, then commits in vain.
    step(&mut c, id, &mut sc, 2).unwrap();
    drop(c);
    let mut d = Store::connect(&url.parse().unwrap(), Durability::Normal)
        .unwrap()
        .with_lease_ttl(std::time::Duration::from_millis(100));
    let (_, mut sd) = d.open_session("ann", &model, settings.clone()).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut e = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
    let (_, se) = e.open_session("ann", &model, settings).unwrap();
    assert!(matches!(
        step(&mut d, id, &mut sd, 3),
        Err(Error::SessionElsewhere { .. })
    ));
    assert_eq!(e.info(id).unwrap().steps, 3);
    assert_eq!(se.steps(), 3);
}

#[test]
fn a_labs_file_copies_into_postgres_and_resumes_to_the_same_state() {
    use teleop_store::query::{QueryAnswer, StepOrigin};
    use teleop_store::{Durability, Store, copy_to_postgres};
    let Some(pg) = server("copying a SQLite file into PostgreSQL") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let model = controller(dir.path(), 5);
    let lab = dir.path().join("lab.db");
    let methods = [
        MethodKind::Acqr,
        MethodKind::PersistentPid,
        MethodKind::Dtaci,
    ];
    let mut states = Vec::new();
    {
        let mut store = Store::open(&lab, Durability::Normal)
            .unwrap()
            .with_snapshot_every(50);
        for (i, method) in methods.into_iter().enumerate() {
            let settings = SessionSettings::new()
                .method(method.spec())
                .check()
                .unwrap();
            let (id, mut s) = store
                .open_session(&format!("p{i}"), &model, settings)
                .unwrap();
            for k in 0..120 {
                let (state, input, truth) = sample(k + i as u64);
                s.decide(&state, &input).unwrap();
                s.feedback(&truth).unwrap();
                let origin = if k % 30 == 0 {
                    let answer = QueryAnswer {
                        answer: "goal:blue".into(),
                        seconds: 1.5,
                    };
                    StepOrigin::new(None, Some(answer)).unwrap()
                } else {
                    StepOrigin::default()
                };
                store.commit_step_from(id, &s, &origin).unwrap();
            }
            states.push((
                format!("p{i}"),
                serde_json::to_string(&s.calibrator().state()).unwrap(),
            ));
        }
    }
    let before = std::fs::read(&lab).unwrap();
    let url = pg.url("teleop", Some(PASSWORD), "calib");
    let mut target = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
    // The server's labels folder: one save (its CSV, its cost file, its
    // summary row) and a file that is not a save.
    let labels = dir.path().join("labels");
    std::fs::create_dir(&labels).unwrap();
    let csv_text =
        "user,group,traj,t,s0,u0,a0\nann,006,1,0,0.1,0.5,0.001\nann,006,1,1,0.1,0.5,0.001\n";
    let cost_text = "person,query,group,traj,t,seconds\nann,0,006,1,0,1.5\nann,1,006,1,1,2.5\n";
    std::fs::write(labels.join("ann-1700000000000.csv"), csv_text).unwrap();
    std::fs::write(labels.join("ann-1700000000000-cost.csv"), cost_text).unwrap();
    std::fs::write(
        labels.join("labeling-cost.csv"),
        "person,file,queries,seconds,seconds_per_query,source\nann,ann-1700000000000.csv,2,4,2,lab.csv\n",
    )
    .unwrap();
    std::fs::write(labels.join("notes.txt"), "not a save").unwrap();
    let report = copy_to_postgres(&lab, Some(&labels), &mut target).unwrap();
    assert_eq!(
        (
            report.sessions,
            report.steps,
            report.queries,
            report.snapshots,
            report.labels
        ),
        (3, 360, 12, 3, 1)
    );
    assert_eq!(
        std::fs::read(&lab).unwrap(),
        before,
        "the file is only read"
    );
    for (user, state) in &states {
        let info = target.find(user, model.path()).unwrap().unwrap();
        let resumed = target.resume(info.id, &model).unwrap();
        assert_eq!(resumed.steps(), 120);
        assert_eq!(
            &serde_json::to_string(&resumed.calibrator().state()).unwrap(),
            state,
            "{user}"
        );
        // The exports are the file's, byte for byte (but for the session's id).
        let mut lab_store = Store::open_reader(&lab).unwrap();
        let lab_id = lab_store.find(user, model.path()).unwrap().unwrap().id;
        let csv = |t: teleop_data::Transitions| {
            let mut out = Vec::new();
            t.write_to(&mut out).unwrap();
            String::from_utf8(out).unwrap()
        };
        let ours = csv(target.transitions(info.id).unwrap());
        let theirs = csv(lab_store.transitions(lab_id).unwrap());
        assert_eq!(
            ours.replace(&format!(",{},", info.id), ",ID,"),
            theirs.replace(&format!(",{lab_id},"), ",ID,"),
            "{user}"
        );
        assert_eq!(ours.lines().count(), 121);
        let (mut q, mut r) = (
            target.queries(info.id).unwrap(),
            lab_store.queries(lab_id).unwrap(),
        );
        assert_eq!(q.count, 4);
        (q.session, r.session) = (0, 0);
        assert_eq!(q, r, "{user}");
    }
    // Copying again would give the same users second sessions: refused, nothing written.
    let count = |pg: &Postgres| {
        pg.psql(
            "calib",
            "SELECT (SELECT COUNT(*) FROM sessions) || ',' || (SELECT COUNT(*) FROM steps)",
        )
        .unwrap()
    };
    let was = count(&pg);
    assert!(matches!(
        copy_to_postgres(&lab, None, &mut target),
        Err(Error::CopyConflict { .. })
    ));
    assert_eq!(count(&pg), was);
    assert_eq!(was, "3,360");
    // The label save came across whole, its costs with it.
    let stored = target.stored_labels().unwrap();
    assert_eq!(
        stored,
        vec![(
            "ann-1700000000000".to_string(),
            csv_text.to_string(),
            cost_text.to_string()
        )]
    );
    let costs = target.label_costs().unwrap();
    assert_eq!(
        (costs[0].person.as_str(), costs[0].queries, costs[0].seconds),
        ("ann", 2, 4.0)
    );
    assert_eq!(
        pg.psql("calib", "SELECT source FROM labels").unwrap(),
        "lab.csv"
    );
}

/// Every class of value a session accepts comes back bit for bit from
/// PostgreSQL, for every method: `-0.0` (truths, means, and so scores and
/// lambdas), subnormals, and the largest values an f32 network takes.
#[test]
fn every_value_class_resumes_bit_for_bit_from_postgres_for_every_method() {
    let Some(pg) = server("the PostgreSQL engine's value classes") else {
        return;
    };
    const DIM: usize = 3;
    let f32_max = teleop_testkit::F32_MAX;
    let (tiny, big) = (teleop_testkit::TINY, teleop_testkit::LARGEST);
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut pick = |from: &[f64]| {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        from[(seed >> 33) as usize % from.len()]
    };
    let client = ModelHandle::client(teleop_model::PredictorDims {
        state: 0,
        input: 0,
        action: DIM,
    })
    .unwrap();
    let url = pg.url("teleop", Some(PASSWORD), "calib");
    for (i, method) in MethodKind::ALL.into_iter().enumerate() {
        for class in 0..3 {
            let settings = SessionSettings::new()
                .method(method.spec())
                .check()
                .unwrap();
            let user = format!("v{i}-{class}");
            let (id, live) = {
                let mut store = Store::connect(&url.parse().unwrap(), Durability::Normal)
                    .unwrap()
                    .with_snapshot_every(25);
                let (id, mut s) = store.open_session(&user, &client, settings).unwrap();
                for _ in 0..60 {
                    let (mut lo, mut mean, mut hi, mut truth) = (vec![], vec![], vec![], vec![]);
                    for _ in 0..DIM {
                        let (l, m, h, t) = match class {
                            0 => {
                                let m = pick(&[0.0, 0.0, -0.0]);
                                (-1.0, m, 1.0, pick(&[-0.0, -0.0, 0.0, 1e-4]))
                            }
                            1 => {
                                let (m, w) = (pick(&tiny), pick(&tiny).abs());
                                (m - w, m, m + w, pick(&tiny))
                            }
                            _ => (-f32_max, pick(&big), f32_max, pick(&big)),
                        };
                        lo.push(l);
                        mean.push(m);
                        hi.push(h);
                        truth.push(t);
                    }
                    // A refused decision or feedback changes nothing: go on.
                    if s.decide_with(&[], &[], &lo, &mean, &hi).is_err()
                        || s.feedback(&truth).is_err()
                    {
                        continue;
                    }
                    store.commit_step(id, &s).unwrap();
                }
                // End on an acknowledged step (a decision whose feedback was
                // refused stays pending in memory only).
                s.decide_with(&[], &[], &[-1.0; DIM], &[0.0; DIM], &[1.0; DIM])
                    .unwrap();
                s.feedback(&[0.25; DIM]).unwrap();
                store.commit_step(id, &s).unwrap();
                (id, s)
            };
            let mut store = Store::connect(&url.parse().unwrap(), Durability::Normal).unwrap();
            let resumed = store.resume(id, &client).unwrap();
            assert_eq!(resumed.steps(), live.steps(), "{method:?} class {class}");
            assert_eq!(
                serde_json::to_string(&resumed.calibrator().state()).unwrap(),
                serde_json::to_string(&live.calibrator().state()).unwrap(),
                "{method:?} class {class}"
            );
        }
    }
}

/// `openssl` with `args`, in `dir`.
fn openssl(dir: &std::path::Path, args: &[&str]) {
    let out = std::process::Command::new("openssl")
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A root certificate `name`.pem (key `name`.key) in `dir`.
fn root(dir: &std::path::Path, name: &str) {
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-days",
            "2",
            "-subj",
            &format!("/CN={name}"),
            "-keyout",
            &format!("{name}.key"),
            "-out",
            &format!("{name}.pem"),
        ],
    );
}

#[test]
fn tls_connects_as_sslmode_asks_and_refuses_a_certificate_it_cannot_trust() {
    let Some(pg) = server("the PostgreSQL engine over TLS") else {
        return;
    };
    let data = std::path::PathBuf::from(pg.psql("postgres", "SHOW data_directory").unwrap());
    let dir = tempfile::tempdir().unwrap();
    // A root, a server certificate it signs for the name `localhost` only, and
    // another root that signed nothing here.
    root(dir.path(), "lab-root");
    root(dir.path(), "other-root");
    openssl(
        dir.path(),
        &[
            "req",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-subj",
            "/CN=localhost",
            "-keyout",
            "server.key",
            "-out",
            "server.csr",
        ],
    );
    std::fs::write(dir.path().join("ext.cnf"), "subjectAltName=DNS:localhost\n").unwrap();
    openssl(
        dir.path(),
        &[
            "x509",
            "-req",
            "-in",
            "server.csr",
            "-CA",
            "lab-root.pem",
            "-CAkey",
            "lab-root.key",
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            "ext.cnf",
            "-out",
            "server.pem",
        ],
    );
    // The server's key and certificate in its data folder, its own and private;
    // TCP connections must use TLS.
    use std::os::unix::fs::MetadataExt;
    let owner = std::fs::metadata(&data).unwrap();
    for f in ["server.pem", "server.key"] {
        std::fs::copy(dir.path().join(f), data.join(f)).unwrap();
        std::os::unix::fs::chown(data.join(f), Some(owner.uid()), Some(owner.gid())).unwrap();
        std::fs::set_permissions(
            data.join(f),
            std::os::unix::fs::PermissionsExt::from_mode(0o600),
        )
        .unwrap();
    }
    for sql in [
        "ALTER SYSTEM SET ssl = on",
        "ALTER SYSTEM SET ssl_cert_file = 'server.pem'",
        "ALTER SYSTEM SET ssl_key_file = 'server.key'",
    ] {
        pg.psql("postgres", sql).unwrap();
    }
    let hba = data.join("pg_hba.conf");
    let rules = std::fs::read_to_string(&hba).unwrap();
    let rules: String = rules
        .lines()
        .map(|l| match l.strip_prefix("host ") {
            Some(rest) => format!("hostssl {rest}\n"),
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::write(&hba, rules).unwrap();
    pg.psql("postgres", "SELECT pg_reload_conf()").unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));

    let port = pg.port();
    let root_of = |name: &str| dir.path().join(format!("{name}.pem")).display().to_string();
    let url = |host: &str, params: &str| {
        format!("postgres://teleop:{PASSWORD}@{host}:{port}/calib?hostaddr=127.0.0.1&{params}")
    };
    let lab = root_of("lab-root");
    let tls_sessions = || {
        pg.psql("postgres", "SELECT count(*) FROM pg_stat_ssl WHERE ssl")
            .unwrap()
            .parse::<u32>()
            .unwrap()
    };
    for ok in [
        url("127.0.0.1", "sslmode=require"),
        url(
            "localhost",
            &format!("sslmode=verify-full&sslrootcert={lab}"),
        ),
        // verify-ca checks the chain, not the name.
        url("127.0.0.1", &format!("sslmode=verify-ca&sslrootcert={lab}")),
    ] {
        let store = Store::connect(&ok.parse().unwrap(), Durability::Normal);
        let store = store.unwrap_or_else(|e| panic!("{ok}: {e}"));
        assert!(tls_sessions() >= 1, "{ok}: the connection is not encrypted");
        drop(store);
    }
    for (bad, needle) in [
        // The server takes TCP over TLS only.
        (url("127.0.0.1", "sslmode=disable"), "no encryption"),
        // Signed for `localhost`, asked for 127.0.0.1.
        (
            url(
                "127.0.0.1",
                &format!("sslmode=verify-full&sslrootcert={lab}"),
            ),
            "not valid for name",
        ),
        (
            url(
                "localhost",
                &format!("sslmode=verify-full&sslrootcert={}", root_of("other-root")),
            ),
            "UnknownIssuer",
        ),
        (
            url(
                "localhost",
                "sslmode=verify-full&sslrootcert=/nonexistent/root.pem",
            ),
            "/nonexistent/root.pem",
        ),
        (url("localhost", "sslmode=sometimes"), "sslmode=sometimes"),
    ] {
        let err = Store::connect(&bad.parse().unwrap(), Durability::Normal)
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{bad}: {err}");
        assert!(!err.contains(PASSWORD), "{err}");
        assert_eq!(err.lines().count(), 1, "one line: {err}");
    }
}

#[test]
fn a_read_only_role_is_refused_at_open_and_an_older_schema_is_migrated() {
    let Some(pg) = server("the PostgreSQL engine's roles and migrations") else {
        return;
    };
    let url = pg.url("teleop", Some(PASSWORD), "calib");
    let db: teleop_store::DbUrl = url.parse().unwrap();
    let created = teleop_store::migrate(&db).unwrap();
    assert_eq!((created.from, created.to), (None, 5));
    pg.psql("postgres", "CREATE ROLE viewer LOGIN PASSWORD 'view-pw-9'")
        .unwrap();
    pg.psql(
        "calib",
        "GRANT SELECT ON ALL TABLES IN SCHEMA public TO viewer",
    )
    .unwrap();
    pg.psql("postgres", "CREATE DATABASE empty OWNER teleop")
        .unwrap();
    let tables = "SELECT string_agg(relname, ',' ORDER BY relname) FROM pg_class \
                  WHERE relnamespace = 'public'::regnamespace AND relkind = 'r'";
    let before = (
        pg.psql("calib", tables).unwrap(),
        pg.psql("empty", tables).unwrap(),
    );
    // Tables it may read but not write; an empty database it may not create in.
    for (target, needle) in [("calib", "may not write"), ("empty", "permission denied")] {
        let viewer = pg.url("viewer", Some("view-pw-9"), target);
        let err = Store::connect(&viewer.parse().unwrap(), Durability::Normal)
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{target}: {err}");
        assert!(
            err.contains("viewer@") && !err.contains("view-pw-9"),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    assert_eq!(
        (
            pg.psql("calib", tables).unwrap(),
            pg.psql("empty", tables).unwrap()
        ),
        before,
        "a refused open changed nothing"
    );
    // Version 4 (no adaptation tables), version 3 (a label at every step),
    // version 2 (no label mode's saves yet) and version 1 (nor wanted
    // leases) are brought to 5, once.
    let to_4 = "DROP TABLE adapted_versions, refused_rounds; UPDATE cteleop_schema SET version = 4";
    pg.psql("calib", to_4).unwrap();
    let m = teleop_store::migrate(&db).unwrap();
    assert_eq!((m.engine, m.from, m.to), ("postgres", Some(4), 5));
    let to_3 = format!(
        "{to_4}; ALTER TABLE steps DROP COLUMN label_prob, DROP COLUMN asked, \
         ALTER COLUMN truth SET NOT NULL, ALTER COLUMN err SET NOT NULL; \
         UPDATE cteleop_schema SET version = 3"
    );
    pg.psql("calib", &to_3).unwrap();
    let m = teleop_store::migrate(&db).unwrap();
    assert_eq!((m.engine, m.from, m.to), ("postgres", Some(3), 5));
    let to_2 =
        format!("{to_3}; DROP TABLE label_queries, labels; UPDATE cteleop_schema SET version = 2");
    pg.psql("calib", &to_2).unwrap();
    let m = teleop_store::migrate(&db).unwrap();
    assert_eq!((m.engine, m.from, m.to), ("postgres", Some(2), 5));
    pg.psql("calib", &to_2).unwrap();
    pg.psql(
        "calib",
        "ALTER TABLE leases DROP COLUMN wanted_at; UPDATE cteleop_schema SET version = 1",
    )
    .unwrap();
    let m = teleop_store::migrate(&db).unwrap();
    assert_eq!((m.from, m.to), (Some(1), 5));
    assert_eq!(teleop_store::migrate(&db).unwrap().from, Some(5));
    // The migrated schema takes steps with no label, and resumes them.
    let dir = tempfile::tempdir().unwrap();
    let model = controller(dir.path(), 4);
    let mut store = Store::connect(&db, Durability::Normal).unwrap();
    let settings = SessionSettings::new()
        .method(conformal::MethodKind::Pid.spec())
        .query("random:0.5".parse().unwrap())
        .label_seed(2)
        .check()
        .unwrap();
    let (id, mut s) = store.open_session("ana", &model, settings).unwrap();
    for k in 0..40 {
        let (state, input, truth) = sample(k);
        if s.decide(&state, &input).unwrap().ask {
            s.feedback(&truth).unwrap();
        } else {
            s.skip().unwrap();
        }
        store.commit_step(id, &s).unwrap();
    }
    let (steps, asked, state) = (s.steps(), s.asked(), s.calibrator().state());
    assert!((5..35).contains(&asked), "{asked} of 40 asked");
    drop(s);
    store.release(id).unwrap();
    let resumed = store.resume(id, &model).unwrap();
    assert_eq!((resumed.steps(), resumed.asked()), (steps, asked));
    assert_eq!(
        serde_json::to_string(&resumed.calibrator().state()).unwrap(),
        serde_json::to_string(&state).unwrap()
    );
}

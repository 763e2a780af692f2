//! The debugger app: the engine's re-run from an edited frame (earlier frames and other
//! trackers untouched, checkpoints exact), the UI driven through egui_kittest (keys,
//! buttons, a rule parameter edited in its panel, the articulated debugger's parameters
//! typed into their widgets), the numbers the panels show read through the harness and
//! checked against the engine's reports, and snapshots of the main window and each panel
//! rendered with wgpu (Mesa's lavapipe in CI, where no pixel may differ) against
//! `tests/snapshots/`. `UPDATE_SNAPSHOTS=1 cargo test --test app` regenerates the pictures.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure
#![cfg(feature = "app")]

use beliefscope::StepReport;
use beliefscope::app::{App, Engine, Panel, harness, select_particle};
use beliefscope::filter::{FixedParams, RuleConfig};
use beliefscope::render::WgpuRenderer;
use egui::accesskit::Role;
use egui_kittest::SnapshotOptions;
use egui_kittest::kittest::{NodeT, Queryable, by};

use beliefscope::run::{RunSpec, TrackerOptions, TrackerSpec};

fn options(trackers: &[&str], particles: usize) -> RunSpec {
    RunSpec {
        sequence: "builtin:occluded-mug".into(),
        trackers: TrackerSpec::from_names(
            &trackers.join(","),
            &TrackerOptions::particles(particles),
        )
        .expect("known trackers"),
        ..RunSpec::debugger_default()
    }
}

fn reports(app: &App, t: usize) -> Vec<StepReport> {
    app.records(t)
        .iter()
        .map(|r| r.report.without_timings())
        .collect()
}

#[test]
fn editing_a_rule_reruns_that_tracker_from_the_frame_only() {
    let opts = options(&["chpf", "fixed"], 40);
    let mut engine = Engine::open(&opts).expect("engine");
    engine.run_to(9, |_, _| {}).expect("run");
    let before = engine_reports(&engine, 2);
    assert_eq!(before[1].len(), 10);

    // The same rule put back at frame 4: the checkpoint restores the filter exactly, so
    // the re-run is bit for bit the original run.
    let same = engine.config(1).expect("config").rule.clone();
    engine.set_rule(1, 4, same).expect("same rule");
    assert_eq!(engine.steps(1).len(), 4);
    engine.run_to(9, |_, _| {}).expect("re-run");
    let again: Vec<StepReport> = engine
        .steps(1)
        .iter()
        .map(|r| r.report.without_timings())
        .collect();
    assert_eq!(again, before[1]);

    // A new rate from frame 6: frames 0..6 unchanged, 6.. re-run with the new rate, and
    // the other tracker untouched.
    engine
        .set_rule(1, 6, RuleConfig::Fixed(FixedParams { rate: 0.7 }))
        .expect("new rule");
    engine.run_to(9, |_, _| {}).expect("re-run");
    let edited: Vec<StepReport> = engine
        .steps(1)
        .iter()
        .map(|r| r.report.without_timings())
        .collect();
    assert_eq!(edited.len(), 10);
    assert_eq!(edited[..6], before[1][..6]);
    for r in &edited[6..] {
        assert_eq!(r.plan.rate, 0.7);
        assert_eq!(r.from_candidates, 28);
    }
    assert_ne!(edited[6..], before[1][6..]);
    let chpf: Vec<StepReport> = engine
        .steps(0)
        .iter()
        .map(|r| r.report.without_timings())
        .collect();
    assert_eq!(chpf, before[0]);
    assert!(matches!(
        engine.config(1).map(|c| &c.rule),
        Some(RuleConfig::Fixed(FixedParams { rate })) if *rate == 0.7
    ));
}

#[test]
fn a_bad_parameter_is_refused_with_its_key() {
    let mut engine = Engine::open(&options(&["fixed"], 20)).expect("engine");
    engine.run_to(2, |_, _| {}).expect("run");
    let err = engine
        .set_rule(0, 1, RuleConfig::Fixed(FixedParams { rate: 1.5 }))
        .expect_err("rate 1.5 is out of range");
    assert!(err.to_string().contains("rule.rate"), "{err}");
}

#[test]
fn unknown_trackers_and_sequences_are_clear_errors() {
    let err = TrackerSpec::from_names("nonsense", &TrackerOptions::default()).expect_err("unknown");
    assert!(err.to_string().contains("nonsense"), "{err}");
    let mut bad = options(&["chpf"], 20);
    bad.sequence = "builtin:no-such".into();
    let err = Engine::open(&bad).expect_err("unknown sequence");
    assert!(err.to_string().contains("no-such"), "{err}");
}

/// Drives the whole window through the harness (no renderer needed): keys and buttons
/// step, a parameter typed into the rule panel re-runs that tracker from the frame.
#[test]
fn the_ui_steps_and_a_rule_edit_reruns_from_the_current_frame() {
    let mut app = App::new(&options(&["chpf", "fixed"], 40), || {}).expect("app");
    app.wait_idle();
    let mut h = egui_kittest::Harness::builder()
        .with_size(egui::vec2(1400.0, 900.0))
        .build_ui_state(|ui, app: &mut App| Panel::Main.show(app, ui), app);
    h.run_steps(2);
    for _ in 0..2 {
        h.key_press(egui::Key::ArrowRight);
        h.run_steps(2);
        h.state_mut().wait_idle();
    }
    h.get_by_label(">").click();
    h.run_steps(2);
    h.state_mut().wait_idle();
    h.run_steps(2);
    assert_eq!(h.state().current_frame(), 3);
    let before = reports(h.state(), 1);
    let chpf_before = reports(h.state(), 0);
    assert_eq!(before.len(), 4);
    assert_eq!(before[3].plan.rate, 0.5, "the fixed rule's default rate");

    // Edit `rate` in the fixed tracker's panel.
    h.get_by_label("rate").set_value_accesskit(0.15);
    h.run_steps(2);
    h.state_mut().wait_idle();
    h.run_steps(2);
    let after = reports(h.state(), 1);
    assert_eq!(after.len(), 4);
    assert_eq!(after[..3], before[..3], "earlier frames are unchanged");
    assert_eq!(after[3].plan.rate, 0.15, "frame 3 re-ran with the new rate");
    assert_eq!(
        reports(h.state(), 0),
        chpf_before,
        "the other tracker is untouched"
    );
    match &h.state().config(1).expect("config").rule {
        RuleConfig::Fixed(p) => assert_eq!(p.rate, 0.15),
        other => panic!("rule is {other:?}"),
    }

    // Home and End jump; Left steps back without re-running anything.
    h.key_press(egui::Key::ArrowLeft);
    h.run_steps(2);
    assert_eq!(h.state().current_frame(), 2);
    assert_eq!(reports(h.state(), 1), after);
    h.key_press(egui::Key::Home);
    h.run_steps(2);
    assert_eq!(h.state().current_frame(), 0);
}

/// A jump to a tracked frame outside the UI's cache is drawn in the jump's own UI frame
/// when the worker brings the frame within the wait ([`App::set_frame_wait`], long here so
/// that the test does not depend on the machine's speed; `bench --long-sequence` measures
/// the default's): also when other updates (another frame, the trackers' steps) come
/// first, and when the frame left the cache before it came and is asked for again.
#[test]
fn a_jump_shows_its_frame_in_its_own_ui_frame() {
    let mut app = App::new(&options(&["chpf"], 40), || {}).expect("app");
    app.go_to(19);
    app.wait_idle();
    let mut h = egui_kittest::Harness::builder()
        .with_size(egui::vec2(1400.0, 900.0))
        .build_ui_state(|ui, app: &mut App| Panel::Main.show(app, ui), app);
    h.run_steps(2);
    let loading =
        |h: &egui_kittest::Harness<'_, App>| h.query_by_label("loading the frame…").is_some();
    h.state_mut()
        .set_frame_wait(std::time::Duration::from_secs(30));
    for target in [0, 12, 3, 19, 7] {
        h.state_mut().go_to(target);
        assert!(!h.state().frame_loaded(), "frame {target} was cached");
        h.step();
        assert!(h.state().frame_loaded(), "frame {target} not in hand");
        assert!(
            !loading(&h),
            "frame {target}: its UI frame says it is loading"
        );
    }
    // Frame 27 and the steps up to it are asked for first, then frame 2: the wait is for
    // frame 2, past frame 27 and the steps that come before it.
    h.state_mut().set_frame_wait(std::time::Duration::MAX);
    h.state_mut().go_to(27);
    h.state_mut().go_to(2);
    h.step();
    assert_eq!(h.state().current_frame(), 2);
    assert!(
        h.state().frame_loaded() && !loading(&h),
        "frame 2 not drawn"
    );
    h.state_mut().wait_idle();
    assert_eq!(
        reports(h.state(), 0).len(),
        28,
        "the steps that came meanwhile"
    );
    // Frame 10 asked for but left before it came (its answer is dropped from the cache
    // around frame 2), then asked for again: it is read again.
    h.state_mut().set_frame_wait(std::time::Duration::ZERO);
    h.state_mut().go_to(10);
    h.state_mut().go_to(2);
    h.state_mut().wait_idle();
    h.state_mut()
        .set_frame_wait(std::time::Duration::from_secs(30));
    h.state_mut().go_to(10);
    h.step();
    assert!(
        h.state().frame_loaded() && !loading(&h),
        "frame 10 asked for again"
    );
}

fn gpu_available() -> bool {
    match WgpuRenderer::new() {
        Ok(_) => true,
        Err(e) if std::env::var("BELIEFSCOPE_REQUIRE_GPU").as_deref() == Ok("1") => {
            panic!("BELIEFSCOPE_REQUIRE_GPU=1 but {e}")
        }
        Err(e) => {
            eprintln!("skipped: no wgpu adapter for the snapshots ({e})");
            false
        }
    }
}

/// The adapter the snapshots render on (the one egui_kittest's default setup picks, a
/// software rasteriser first, as `beliefscope::app::snapshot_renderer` asks for it), and
/// whether it is Mesa's lavapipe: `llvmpipe …` on Vulkan (not llvmpipe behind GL).
fn snapshot_adapter() -> &'static (String, bool) {
    use eframe::egui_wgpu::wgpu::Backend;
    static ADAPTER: std::sync::OnceLock<(String, bool)> = std::sync::OnceLock::new();
    ADAPTER.get_or_init(|| {
        let state = egui_kittest::wgpu::create_render_state(
            egui_kittest::wgpu::default_wgpu_setup(),
            eframe::egui_wgpu::RendererOptions::PREDICTABLE,
        );
        let info = state.adapter.get_info();
        let lavapipe = info.backend == Backend::Vulkan && info.name.starts_with("llvmpipe");
        (format!("{} ({:?})", info.name, info.backend), lavapipe)
    })
}

/// How close a render must be to its golden. On Mesa's lavapipe (what CI installs, and
/// what the goldens were made with) a render is reproduced bit for bit, so no pixel may
/// differ at all (threshold 0: any change of colour fails): a changed digit, a moved
/// line, a recoloured particle fail. On any other adapter text anti-aliasing and
/// blending differ a little from lavapipe's, so the comparison is tolerant there (20
/// pixels, each by up to 0.6) and pins the layout only; the numbers shown are checked
/// through the harness either way ([`check_shown_numbers`]).
fn snapshot_options() -> SnapshotOptions {
    let (adapter, lavapipe) = snapshot_adapter();
    if *lavapipe {
        SnapshotOptions::new().threshold(0.0).max_failed_pixels(0)
    } else {
        eprintln!("snapshots on {adapter}, not lavapipe: compared with tolerance");
        SnapshotOptions::new().threshold(0.6).max_failed_pixels(20)
    }
}

/// The run the 6D snapshots show, at [`SNAPSHOT_FRAME`].
fn snapshot_spec() -> RunSpec {
    options(&["chpf", "srl", "augmcl"], 60)
}

const SNAPSHOT_FRAME: usize = 5;

/// The engine's own reports of [`snapshot_spec`] at [`SNAPSHOT_FRAME`], one per tracker:
/// a run of its own, apart from the app's worker, once for this file.
fn engine_reports_at_snapshot_frame() -> &'static [StepReport] {
    static REPORTS: std::sync::OnceLock<Vec<StepReport>> = std::sync::OnceLock::new();
    REPORTS.get_or_init(|| {
        let mut engine = Engine::open(&snapshot_spec()).expect("engine");
        engine.run_to(SNAPSHOT_FRAME, |_, _| {}).expect("run");
        (0..engine.tracker_names().len())
            .map(|t| engine.steps(t)[SNAPSHOT_FRAME].report.without_timings())
            .collect()
    })
}

/// Every node's text in the order the UI laid them out: a label's text, a widget's name.
fn texts<State>(h: &egui_kittest::Harness<'_, State>) -> Vec<String> {
    h.query_all(by())
        .filter_map(|n| {
            let node = n.accesskit_node();
            if node.role() == Role::Label {
                node.value()
            } else {
                node.label()
            }
        })
        .collect()
}

/// The texts shown right after each `key` (a grid's value beside its name).
fn after<'a>(texts: &'a [String], key: &str) -> Vec<&'a str> {
    texts
        .windows(2)
        .filter(|w| w[0] == key)
        .map(|w| w[1].as_str())
        .collect()
}

/// The numbers `panel` shows at [`SNAPSHOT_FRAME`] with CH-PF's best particle selected,
/// read through the harness, are the engine's: the frame's time, each tracker's rate at
/// this frame (in its own rule panel), the particle's L / C / A and weight (as the report
/// holds them for it) and the L / C / A its explanation's pixels give.
fn check_shown_numbers<State>(h: &egui_kittest::Harness<'_, State>, panel: Panel, len: usize) {
    let reports = engine_reports_at_snapshot_frame();
    let shown = texts(h);
    let has = |want: &str| shown.iter().any(|t| t == want);
    if matches!(panel, Panel::Main | Panel::Timeline) {
        let time = format!(
            "{SNAPSHOT_FRAME} / {}   t = {:.3} s",
            len - 1,
            reports[0].time_s
        );
        assert!(has(&time), "no `{time}` in {shown:?}");
    }
    if matches!(panel, Panel::Main | Panel::Rules) {
        // The rates differ, so a rate shown in another tracker's panel is caught too.
        let rates: Vec<f64> = reports.iter().map(|r| r.plan.rate).collect();
        for (i, a) in rates.iter().enumerate() {
            for b in &rates[i + 1..] {
                assert_ne!(format!("{a:.3}"), format!("{b:.3}"), "rates {rates:?}");
            }
        }
        for r in reports {
            let header = format!("{} · rule ", r.tracker);
            let from = shown
                .iter()
                .position(|t| t.starts_with(&header))
                .unwrap_or_else(|| panic!("no `{header}` panel in {shown:?}"));
            let rate = shown[from..]
                .iter()
                .find(|t| t.starts_with("rate at this frame"))
                .unwrap_or_else(|| panic!("no rate in {}'s panel", r.tracker));
            assert_eq!(
                *rate,
                format!("rate at this frame: {:.3}", r.plan.rate),
                "{}'s rate at frame {SNAPSHOT_FRAME}",
                r.tracker
            );
        }
    }
    if matches!(panel, Panel::Main | Panel::Inspector) {
        let r = &reports[0];
        let best = r.best_index;
        let e = r.evidence[best];
        for (key, want) in [
            ("tracker", format!("{}, particle {best}", r.tracker)),
            ("support L", format!("{:.4}", e.likelihood)),
            ("doubt C", format!("{:.4}", e.doubt)),
            ("ambiguity A", format!("{:.4}", e.ambiguity)),
            ("weight", format!("{:.5}", r.weights[best])),
        ] {
            assert_eq!(after(&shown, key), [want.as_str()], "the inspector's {key}");
        }
        assert!(has(&format!("frame {SNAPSHOT_FRAME}")), "{shown:?}");
        let pixels = format!(
            "from these pixels: L {:.3}, C {:.3}, A {:.3}",
            e.likelihood, e.doubt, e.ambiguity
        );
        assert!(has(&pixels), "no `{pixels}` in {shown:?}");
    }
}

/// The app at frame 5 with CH-PF's best particle selected, shown as `panel`: the numbers
/// it shows checked against the engine's reports, and where an adapter exists, its
/// picture against the golden `name`.
fn snapshot_of(panel: Panel, size: [f32; 2], name: &str) {
    let gpu = gpu_available();
    let mut app = App::new(&snapshot_spec(), || {})
        .expect("app")
        .with_timings(false);
    app.go_to(SNAPSHOT_FRAME);
    app.wait_idle();
    let len = app.len();
    for (t, want) in engine_reports_at_snapshot_frame().iter().enumerate() {
        assert_eq!(
            app.records(t)[SNAPSHOT_FRAME].report.without_timings(),
            *want,
            "the app's tracker {t} is the engine's"
        );
    }
    let best = app.records(0)[SNAPSHOT_FRAME].report.best_index;
    select_particle(&mut app, 0, best);
    let mut h = if gpu {
        harness(app, panel, size).expect("an adapter")
    } else {
        egui_kittest::Harness::builder()
            .with_size(egui::vec2(size[0], size[1]))
            .build_ui_state(move |ui, app: &mut App| panel.show(app, ui), app)
    };
    h.run_steps(3);
    h.state_mut().wait_idle();
    h.run_steps(3);
    check_shown_numbers(&h, panel, len);
    if gpu {
        h.snapshot_options(name, &snapshot_options());
    }
}

#[test]
fn snapshot_main_window() {
    snapshot_of(Panel::Main, [1100.0, 720.0], "main_window");
}

#[test]
fn snapshot_timeline() {
    snapshot_of(Panel::Timeline, [900.0, 32.0], "timeline");
}

#[test]
fn snapshot_image_view() {
    snapshot_of(Panel::Image, [400.0, 340.0], "image_view");
}

#[test]
fn snapshot_3d_view() {
    snapshot_of(Panel::View3d, [400.0, 320.0], "view_3d");
}

#[test]
fn snapshot_plots() {
    snapshot_of(Panel::Plots, [900.0, 200.0], "plots");
}

#[test]
fn snapshot_rules() {
    snapshot_of(Panel::Rules, [280.0, 680.0], "rules");
}

#[test]
fn snapshot_inspector() {
    snapshot_of(Panel::Inspector, [240.0, 420.0], "inspector");
}

/// Each tracker's reports (timings stripped) as a worker's updates leave them: a step
/// replaces its frame and what follows, a truncation drops frames; an error fails.
fn replay(updates: Vec<beliefscope::app::engine::Update>, trackers: usize) -> Vec<Vec<StepReport>> {
    use beliefscope::app::engine::Update;
    let mut history: Vec<Vec<StepReport>> = vec![Vec::new(); trackers];
    for u in updates {
        match u {
            Update::Step { tracker, record } => {
                let h = &mut history[tracker];
                h.truncate(record.report.frame);
                h.push(record.report.without_timings());
            }
            Update::Truncate { tracker, from } => history[tracker].truncate(from),
            Update::Error(e) => panic!("{e}"),
            _ => {}
        }
    }
    history
}

/// An engine's reports per tracker, timings stripped.
fn engine_reports(engine: &Engine, trackers: usize) -> Vec<Vec<StepReport>> {
    (0..trackers)
        .map(|t| {
            engine
                .steps(t)
                .iter()
                .map(|r| r.report.without_timings())
                .collect()
        })
        .collect()
}

/// CH-PF and a fixed rule over 31 frames, and the fixed rule's edit to rate 0.7 from
/// frame 5, with an engine run through it in order: what the worker tests compare with.
fn edited_reference() -> (RunSpec, RuleConfig, Engine) {
    let opts = options(&["chpf", "fixed"], 30);
    let edit = RuleConfig::Fixed(FixedParams { rate: 0.7 });
    let mut reference = Engine::open(&opts).expect("engine");
    reference.run_to(4, |_, _| {}).expect("run");
    reference.set_rule(1, 5, edit.clone()).expect("edit");
    reference.run_to(30, |_, _| {}).expect("run");
    (opts, edit, reference)
}

/// An edit sent while the worker runs a long stretch stops that run early and goes first;
/// either way the result is the run with the edit at its frame, bit for bit.
#[test]
fn an_edit_during_a_long_run_gives_the_same_result_as_in_order() {
    use beliefscope::app::EngineWorker;
    use beliefscope::app::engine::Command;
    let (opts, edit, reference) = edited_reference();

    let mut worker = EngineWorker::spawn(Engine::open(&opts).expect("engine"), || {});
    worker.send(Command::RunTo(30));
    worker.send(Command::SetRule {
        tracker: 1,
        from: 5,
        rule: edit,
        rerun_to: 30,
    });
    let history = replay(worker.wait_idle(), 2);
    assert_eq!(history, engine_reports(&reference, 2));
    assert!(history.iter().all(|h| h.len() == 31));
}

/// A frame asked for while the worker runs a long stretch comes before the stretch ends
/// (the run stops at the next frame, the frame is read, the run goes on), and the
/// records are those of the run without it, bit for bit.
#[test]
fn a_frame_load_during_a_long_run_comes_first_and_changes_nothing() {
    use beliefscope::app::EngineWorker;
    use beliefscope::app::engine::{Command, Update};
    let opts = options(&["chpf", "fixed"], 30);
    let mut reference = Engine::open(&opts).expect("engine");
    reference.run_to(30, |_, _| {}).expect("run");

    // The worker waits after its first update (tracker 0's step of frame 0) until the
    // frame is asked for, so that the run is certainly still going when it is.
    let asked = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let gate = asked.clone();
    let mut worker = EngineWorker::spawn(Engine::open(&opts).expect("engine"), move || {
        while !gate.load(std::sync::atomic::Ordering::SeqCst) {
            std::thread::yield_now();
        }
    });
    worker.send(Command::RunTo(30));
    worker.send(Command::LoadFrame(0));
    asked.store(true, std::sync::atomic::Ordering::SeqCst);
    let updates = worker.wait_idle();
    assert!(!worker.busy());
    let loaded = updates
        .iter()
        .position(|u| matches!(u, Update::Frame(f) if f.index == 0))
        .expect("the frame came");
    let last_step = updates
        .iter()
        .rposition(|u| matches!(u, Update::Step { .. }))
        .expect("steps");
    assert!(
        loaded < last_step,
        "the frame came after the run: update {loaded} of {}",
        updates.len()
    );
    let history = replay(updates, 2);
    assert_eq!(history, engine_reports(&reference, 2));
    assert!(history.iter().all(|h| h.len() == 31));
}

/// A run, an edit and a frame load sent back to back: the run stops for the edit, the
/// edit's re-run stops for the load, and every command still finishes (none is lost, so
/// the worker is idle at the end), with the records of the run with the edit.
#[test]
fn a_run_an_edit_and_a_frame_load_back_to_back_all_finish() {
    use beliefscope::app::EngineWorker;
    use beliefscope::app::engine::{Command, Update};
    let (opts, edit, reference) = edited_reference();
    let want = engine_reports(&reference, 2);

    // On a thread of its own, so that a lost command fails the test instead of hanging it.
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let worker_opts = opts.clone();
    std::thread::spawn(move || {
        // The worker waits after its first update until all four are sent, so that the
        // edit and both loads are queued while the run goes on.
        let sent = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let gate = sent.clone();
        let engine = Engine::open(&worker_opts).expect("engine");
        let mut worker = EngineWorker::spawn(engine, move || {
            while !gate.load(std::sync::atomic::Ordering::SeqCst) {
                std::thread::yield_now();
            }
        });
        worker.send(Command::RunTo(30));
        worker.send(Command::SetRule {
            tracker: 1,
            from: 5,
            rule: edit,
            rerun_to: 30,
        });
        worker.send(Command::LoadFrame(0));
        worker.send(Command::LoadFrame(20));
        sent.store(true, std::sync::atomic::Ordering::SeqCst);
        let updates = worker.wait_idle();
        let _ = done_tx.send((updates, worker.busy()));
    });
    let (updates, busy) = done_rx
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("every command finished");
    assert!(!busy);
    let dones = updates
        .iter()
        .filter(|u| matches!(u, Update::Done(_)))
        .count();
    assert_eq!(dones, 4, "one Done per command");
    let frames = updates
        .iter()
        .filter(|u| matches!(u, Update::Frame(_)))
        .count();
    assert_eq!(frames, 2);
    let history = replay(updates, 2);
    assert_eq!(history, want);
}

/// The articulated debugger on a short generated humanoid sequence: both trackers run on
/// the worker; choosing a link in the "link" box shows that node's α, β, γ for each
/// tracker; the slider moves between frames; a snapshot of the window where an adapter
/// exists.
#[test]
fn the_articulated_debugger_shows_the_selected_links_node() {
    use beliefscope::app::articulated::{BpApp, BpAppSetup};

    let setup = BpAppSetup {
        spec: RunSpec {
            sequence: "builtin:lumber/unoccluded/torso-arms".into(),
            trackers: TrackerSpec::from_names("dnbp,wager", &TrackerOptions::particles(30))
                .expect("known"),
            seed: 3,
            frames: Some(4),
            ..RunSpec::default()
        },
        model: Some(lumber_model()),
    };
    let mut app = BpApp::new(setup, || {}).expect("app");
    app.wait_done();
    assert_eq!(app.tracked(), 4);
    let gpu = gpu_available();
    let mut builder = egui_kittest::Harness::builder().with_size(egui::vec2(900.0, 760.0));
    if gpu {
        builder = builder.renderer(beliefscope::app::snapshot_renderer().expect("an adapter"));
    }
    let mut h = builder.build_ui_state(|ui, app: &mut BpApp| app.ui(ui), app);
    // Frame 2: on the first frame every node's shares are alike.
    h.state_mut().go_to(2);
    h.state_mut().wait_done();
    h.run_steps(2);
    assert_eq!(h.state().selected_link(), "left_elbow");
    let elbow: Vec<f64> = (0..2)
        .flat_map(|t| {
            let n = h.state().selected_node(t).expect("a report");
            [n.alpha, n.beta, n.gamma]
        })
        .collect();

    // Choose another link in the box.
    h.get_by_label("link").click();
    h.run_steps(2);
    // Through accesskit: the list is longer than the popup shows.
    h.get_by_label("right_shoulder_pitch").click_accesskit();
    h.run_steps(2);
    assert_eq!(h.state().selected_link(), "right_shoulder_pitch");
    for t in 0..2 {
        let node = h.state().selected_node(t).expect("a report").clone();
        assert_eq!(node.link, "right_shoulder_pitch");
        for share in [node.alpha, node.beta, node.gamma] {
            let text = format!("{share:.3}");
            assert!(
                h.query_all_by_label(&text).next().is_some(),
                "tracker {t}: no label {text} in the table"
            );
        }
    }

    // The elbow's numbers are gone from the table (those the shoulder does not share).
    // Everything the table now shows: shares and mean evidence.
    let shoulder: Vec<String> = (0..2)
        .flat_map(|t| {
            let n = h.state().selected_node(t).expect("a report");
            let mean = |f: fn(&beliefscope::Evidence) -> f64| {
                n.evidence.iter().map(f).sum::<f64>() / n.evidence.len() as f64
            };
            [
                n.alpha,
                n.beta,
                n.gamma,
                mean(|e| e.likelihood),
                mean(|e| e.doubt),
                mean(|e| e.ambiguity),
            ]
            .map(|v| format!("{v:.3}"))
        })
        .collect();
    let gone: Vec<String> = elbow
        .iter()
        .map(|v| format!("{v:.3}"))
        .filter(|v| !shoulder.contains(v))
        .collect();
    assert!(!gone.is_empty(), "the two links' shares differ");
    for text in &gone {
        assert!(
            h.query_all_by_label(text).next().is_none(),
            "the elbow's {text} is still shown"
        );
    }

    // The slider moves to the last frame; the table follows.
    h.state_mut().go_to(3);
    h.state_mut().wait_done();
    h.run_steps(2);
    let wager = h.state().selected_node(1).expect("a report").clone();
    assert!((wager.alpha + wager.beta + wager.gamma - 1.0).abs() < 1e-9);
    assert!(
        h.query_all_by_label(&format!("{:.3}", wager.alpha))
            .next()
            .is_some()
    );
    assert!(
        h.query_all_by_label_contains("frame 3 of 4")
            .next()
            .is_some()
    );

    if gpu {
        // The link box's list closed.
        h.key_press(egui::Key::Escape);
        h.run_steps(2);
        h.snapshot_options("articulated", &snapshot_options());
    }
}

/// The potentials and shape cues learnt from `builtin:lumber-train`, once for this file.
fn lumber_model() -> beliefscope::bp::PairwiseModel {
    use beliefscope::bp::PairwiseModel;
    static MODEL: std::sync::OnceLock<PairwiseModel> = std::sync::OnceLock::new();
    MODEL
        .get_or_init(|| {
            PairwiseModel::learn_lumber_train(
                &beliefscope::robot::humanoid().expect("humanoid"),
                beliefscope::robot::LinkPoint::Centre,
            )
            .expect("model")
        })
        .clone()
}

/// The trackers' parameters are typed into the articulated debugger's widgets and
/// "restart" tracks again with them: DNBP's α at frame 2 follows the new λ (1 − λ²) and
/// its nodes have the new particle count.
#[test]
fn the_articulated_debugger_restarts_with_edited_parameters() {
    use beliefscope::app::articulated::{BpApp, BpAppSetup};

    let setup = BpAppSetup {
        spec: RunSpec {
            sequence: "builtin:lumber/unoccluded/lateral-walk".into(),
            trackers: TrackerSpec::from_names("dnbp", &TrackerOptions::particles(20))
                .expect("known"),
            seed: 1,
            frames: Some(3),
            ..RunSpec::default()
        },
        model: Some(lumber_model()),
    };
    let mut app = BpApp::new(setup, || {}).expect("app");
    app.wait_done();
    app.go_to(2);
    let before = app.selected_node(0).expect("a report").clone();
    assert!((before.alpha - (1.0 - 0.9f64.powi(2))).abs() < 1e-12);
    assert_eq!(before.particles.len(), 20);

    let mut h = egui_kittest::Harness::builder()
        .with_size(egui::vec2(900.0, 760.0))
        .build_ui_state(|ui, app: &mut BpApp| app.ui(ui), app);
    h.run_steps(2);
    h.get_by_label("parameters").click();
    // `run` checks that every widget of the open panel has an accessible name.
    h.run();
    // Type the new values into the widgets as a user does: a click turns the value into
    // a text field with its text selected, the typing replaces it, Enter commits it.
    let shown = |h: &egui_kittest::Harness<'_, BpApp>, name: &str| {
        let text = h.get_by_label(name).value().expect("a value");
        text.parse::<f64>()
            .unwrap_or_else(|e| panic!("{name} shows `{text}`: {e}"))
    };
    for (name, was, typed) in [("dnbp lambda", 0.9, "0.5"), ("particles", 20.0, "12")] {
        assert_eq!(shown(&h, name), was, "{name}");
        h.get_by_label(name).click();
        h.run();
        assert!(h.get_by_label(name).is_focused(), "{name} is being edited");
        h.get_by_label(name).type_text(typed);
        h.run();
        h.key_press(egui::Key::Enter);
        h.run();
        assert!(!h.get_by_label(name).is_focused(), "{name} is committed");
        assert_eq!(shown(&h, name).to_string(), typed, "{name}");
    }
    // Nothing tracks with the edits before the restart.
    assert_eq!(
        h.state()
            .selected_node(0)
            .expect("a report")
            .particles
            .len(),
        20
    );
    h.get_by_label("restart").click();
    h.run_steps(1);
    h.state_mut().wait_done();
    assert_eq!(h.state().tracked(), 3);
    h.state_mut().go_to(2);
    h.run_steps(2);
    let after = h.state().selected_node(0).expect("a report").clone();
    assert!((after.alpha - 0.75).abs() < 1e-12, "{}", after.alpha);
    assert_eq!(after.particles.len(), 12);
    assert!(h.query_all_by_label("0.750").next().is_some());
}

/// The PoseRBPF baselines run in the debugger beside the rules: their panel says what
/// they are, and a clicked particle's inspector shows the share of its rotation posterior
/// in the bin its pose comes from, as the report has it.
#[test]
fn a_pose_rbpf_particle_shows_its_rotation_posterior_share() {
    let mut app = App::new(&options(&["chpf", "rbpf++"], 20), || {}).expect("app");
    app.go_to(2);
    app.wait_idle();
    let report = app.records(1)[2].report.clone();
    assert_eq!(report.rotation_mass.len(), report.particles.len());
    assert!(app.config(1).is_none(), "no reinvigoration rule to edit");
    let best = report.best_index;
    select_particle(&mut app, 1, best);
    let mut h = egui_kittest::Harness::builder()
        .with_size(egui::vec2(300.0, 500.0))
        .build_ui_state(|ui, app: &mut App| Panel::Inspector.show(app, ui), app);
    h.run_steps(2);
    let share = format!(
        "{:.1} % of the posterior",
        100.0 * report.rotation_mass[best]
    );
    assert!(
        h.query_all_by_label(&share).next().is_some(),
        "no `{share}` in the inspector"
    );
    assert!(h.query_all_by_label("best rotation bin").next().is_some());
    let mut rules = egui_kittest::Harness::builder()
        .with_size(egui::vec2(300.0, 700.0))
        .build_ui_state(
            |ui, app: &mut App| Panel::Rules.show(app, ui),
            App::new(&options(&["chpf", "rbpf++"], 20), || {}).expect("app"),
        );
    rules.run_steps(2);
    assert!(
        rules
            .query_all_by_label_contains("PoseRBPF")
            .next()
            .is_some()
    );
    assert!(
        rules.query_all_by_label("50 %").next().is_some(),
        "rbpf++ redraws half"
    );
}

/// With learned evidence the rule panel says so, and a clicked particle's inspector shows
/// its learned doubt, the value the report holds for it, with the gradient image.
#[test]
fn a_particle_under_learned_evidence_shows_its_learned_doubt() {
    let spec = RunSpec {
        evidence: Some(beliefscope::run::EvidenceChoice::Learned(None)),
        ..options(&["chpf"], 20)
    };
    let mut app = App::new(&spec, || {}).expect("app");
    app.go_to(2);
    app.wait_idle();
    let report = app.records(0)[2].report.clone();
    let best = report.best_index;
    select_particle(&mut app, 0, best);
    let mut h = egui_kittest::Harness::builder()
        .with_size(egui::vec2(300.0, 700.0))
        .build_ui_state(|ui, app: &mut App| Panel::Inspector.show(app, ui), app);
    h.run_steps(2);
    let doubt = format!("learned C {:.3}", report.evidence[best].doubt);
    assert!(
        h.query_all_by_label_contains(&doubt).next().is_some(),
        "no `{doubt}` in the inspector"
    );
    let mut rules = egui_kittest::Harness::builder()
        .with_size(egui::vec2(300.0, 700.0))
        .build_ui_state(
            |ui, app: &mut App| Panel::Rules.show(app, ui),
            App::new(&spec, || {}).expect("app"),
        );
    rules.run_steps(2);
    assert!(
        rules
            .query_all_by_label("evidence: learned")
            .next()
            .is_some()
    );
}

/// The labelling view (ch. 4.5) through the harness: five pairs clicked on the frame where
/// a labeller sees the links, the frame registered, the pipeline run, a keyframe rejected
/// with its button, the labels written, and the session saved beside them replaying to
/// the same labels; a snapshot.
#[test]
fn the_labelling_view_registers_labels_and_writes() {
    use beliefscope::app::labelling::LabelApp;
    use beliefscope::dataset::lumber::{LumberScenario, LumberSynthSequence};
    use beliefscope::dataset::recorded::{
        ClickFile, EkfDrift, RecordedSequence, write_recorded_sequence,
    };
    use beliefscope::label::{LabelParams, LabelSession, label_sequence, register_frame};
    // The sequence's folder name is on the snapshot: the same in every run.
    let scratch =
        std::env::temp_dir().join(format!("beliefscope-app-label-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let dir = scratch.join("recording");
    let robot = beliefscope::robot::humanoid().expect("the humanoid");
    let mut scenario = LumberScenario::named("lumber/unoccluded/lateral-walk").expect("known");
    scenario.frames = 21;
    let seq = LumberSynthSequence::new(scenario, robot.clone());
    write_recorded_sequence(&dir, &seq, 21, &EkfDrift::default()).expect("written");
    let recorded = RecordedSequence::open(&dir).expect("opened");
    let truth = recorded.truth().expect("truth").expect("truth.csv");
    let camera = recorded.camera();
    let (_, depth) = recorded.images(0).expect("frame 0");
    let q = recorded.joints(0, &robot).expect("joints");
    let seen = robot.forward_kinematics(&truth[0], &q).expect("poses");
    let out = dir.join("labels");
    let session = LabelSession {
        clicks: ClickFile {
            frame: 0,
            pairs: Vec::new(),
        },
        params: LabelParams {
            keyframe_interval: 10,
            ..LabelParams::default()
        },
    };
    let app = LabelApp::new(recorded, robot.clone(), session, Some(out.clone()));
    let gpu = gpu_available();
    let mut builder = egui_kittest::Harness::builder().with_size(egui::vec2(1000.0, 900.0));
    if gpu {
        builder = builder.renderer(beliefscope::app::snapshot_renderer().expect("an adapter"));
    }
    let mut h = builder.build_ui_state(|ui, app: &mut LabelApp| app.ui(ui), app);
    h.run_steps(2);
    // Where a labeller sees five links: their joint locations' pixels, where the measured
    // depth is on the link (within 15 cm of the location).
    let mut clicked = Vec::new();
    for name in [
        "torso",
        "left_knee",
        "right_knee",
        "left_elbow",
        "right_elbow",
        "left_toe_roll",
        "right_toe_roll",
        "left_hip_pitch",
        "right_hip_pitch",
    ] {
        let k = robot.link_index(name).expect("a link");
        let origin = seen[k].translation;
        let Some(px) = camera.project(origin) else {
            continue;
        };
        let on_link = depth
            .at(px.x.round() as u32, px.y.round() as u32)
            .is_some_and(|d| (d - origin.z).abs() < 0.15);
        if !on_link || clicked.len() == 5 {
            continue;
        }
        assert!(h.state_mut().select_link(name));
        let pos = h
            .state()
            .screen_of([px.x, px.y])
            .expect("the image is drawn");
        h.input_mut().events.push(egui::Event::PointerMoved(pos));
        for pressed in [true, false] {
            h.input_mut().events.push(egui::Event::PointerButton {
                pos,
                button: egui::PointerButton::Primary,
                pressed,
                modifiers: egui::Modifiers::NONE,
            });
        }
        h.run_steps(2);
        clicked.push(k);
    }
    assert_eq!(clicked.len(), 5, "five links in view");
    let pairs = h.state().session().clicks.pairs.clone();
    assert_eq!(pairs.len(), 5, "{:?}", h.state().message());
    let model = robot
        .forward_kinematics(&beliefscope::Pose::IDENTITY, &q)
        .expect("poses");
    for (pair, &k) in pairs.iter().zip(&clicked) {
        assert_eq!(pair.model_m, model[k].translation.to_array());
        let px = camera.project(seen[k].translation).expect("in view");
        let got = pair.frame_px.expect("a pixel");
        assert!(
            (got[0] - px.x).abs() < 1.0 && (got[1] - px.y).abs() < 1.0,
            "{got:?} vs {px}"
        );
    }
    h.get_by_label("register").click();
    h.run_steps(2);
    let registered = h
        .state()
        .registration()
        .expect("registered")
        .camera_from_base();
    let off = registered.translation_distance_to(&truth[0]);
    assert!(off < 0.01, "the registration is {off} m off");
    h.get_by_label("label").click();
    h.run_steps(2);
    let frames: Vec<usize> = h
        .state()
        .run()
        .expect("labelled")
        .keyframes
        .iter()
        .map(|k| k.frame)
        .collect();
    assert_eq!(frames, vec![0, 10, 20]);
    assert!(h.state().run().expect("labelled").keyframes[1].kept);
    h.get_by_label("reject keyframe 10").click();
    h.run_steps(2);
    let run = h.state().run().expect("labelled").clone();
    assert!(!run.keyframes[1].kept);
    assert_eq!(run.keyframes[1].why, "rejected by the labeller");
    assert_eq!(h.state().session().params.rejected_keyframes, vec![10]);
    assert!(h.query_by_label("keep keyframe 10").is_some());
    if gpu {
        // Before writing, whose message names the (per-run) output folder.
        h.state_mut().go_to(10);
        h.run_steps(2);
        h.snapshot_options("labelling", &snapshot_options());
    }
    h.get_by_label("write labels").click();
    h.run_steps(2);
    assert!(
        out.join("pose").join("020.json").is_file(),
        "{:?}",
        h.state().message()
    );
    // The saved session replays to the same labels.
    let saved: LabelSession = serde_json::from_str(
        &std::fs::read_to_string(out.join("session.json")).expect("session.json"),
    )
    .expect("a session");
    assert_eq!(&saved, h.state().session());
    let again = RecordedSequence::open(&dir).expect("opened");
    let registration =
        register_frame(&again, &robot, &saved.clicks, &saved.params).expect("registered");
    let replayed = label_sequence(&again, &robot, &registration, &saved.params).expect("labelled");
    assert_eq!(
        format!("{:?}", replayed.camera_from_base),
        format!("{:?}", run.camera_from_base)
    );
    let _ = std::fs::remove_dir_all(&scratch);
}

//! The GAP8 plan: the tiler's choice against brute force, the L2 arena on random lifetimes, the
//! NanoFlowNet figures at several L2 budgets, and impossible budgets.

mod common;

use nfc::plan::{self, arena, tile};
use nfc::target::{Budgets, COST_MODEL_V1, COST_MODEL_V2, KernelClass, Target};
use proptest::prelude::*;

fn geometry() -> impl Strategy<Value = tile::Geometry> {
    (
        1usize..24,
        1usize..12,
        1usize..12,
        1usize..24,
        1usize..3,
        prop::bool::ANY,
        prop::sample::select(vec![1usize, 3]),
        1usize..3,
    )
        .prop_map(|(ic, h, w, oc, stride, dw, k, bytes)| {
            let oc = if dw { ic } else { oc };
            let oh = (h.saturating_sub(1)) / stride + 1;
            let ow = (w.saturating_sub(1)) / stride + 1;
            tile::Geometry {
                class: if dw {
                    KernelClass::Depthwise
                } else if k == 1 {
                    KernelClass::Pointwise
                } else {
                    KernelClass::Conv
                },
                input: [ic, h, w],
                in_bytes: bytes,
                output: [oc, oh, ow],
                out_bytes: 1,
                rows: tile::RowMap::Window { extent: k, stride },
                channelwise: dw,
                weights_per_pair: k * k,
                params_per_channel: 9,
                work: (oc * oh * ow * if dw { 1 } else { ic } * k * k) as u64,
                head: None,
                wide: false,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]

    /// No tile of the whole space that fits L1 is cheaper than the solver's (under either cost
    /// model), and when nothing fits the solver names the smallest L1 that would.
    #[test]
    fn tiler_is_optimal(g in geometry(), l1 in 64usize..8192, input_l3 in prop::bool::ANY, output_l3 in prop::bool::ANY, v2 in prop::bool::ANY) {
        let homes = tile::Homes { input_l3, output_l3 };
        // both cost models: v2's per-step executor cost must not break the balanced-size argument
        let cm = if v2 { &COST_MODEL_V2 } else { &COST_MODEL_V1 };
        let mut best = f64::INFINITY;
        let mut smallest = usize::MAX;
        let orders: &[tile::Order] = if g.channelwise { &[tile::Order::ChannelsOuter] } else { &[tile::Order::ChannelsOuter, tile::Order::RowsOuter] };
        for &order in orders {
            for channels in 1..=g.output[0] {
                let ks: Vec<usize> = if g.channelwise { vec![channels] } else { (1..=g.input[0]).collect() };
                for in_channels in ks {
                    for rows in 1..=g.output[1] {
                        let c = tile::cost(&g, &tile::Tile { rows, channels, in_channels, order }, cm, homes);
                        smallest = smallest.min(c.l1_bytes);
                        if c.l1_bytes <= l1 {
                            best = best.min(c.cycles);
                        }
                    }
                }
            }
        }
        match tile::solve(&g, cm, homes, l1) {
            Ok(choice) => {
                prop_assert!(choice.cost.l1_bytes <= l1);
                prop_assert!(choice.cost.cycles <= best * (1.0 + 1e-12), "solver {} > brute force {best}", choice.cost.cycles);
            }
            Err(needed) => {
                prop_assert!(best.is_infinite(), "solver found nothing, brute force found {best}");
                prop_assert_eq!(needed, smallest);
            }
        }
    }

    /// The tiler's closed-form L1 bytes are the layout's, every buffer of the layout lies inside
    /// them and no two overlap (plain tiles; fused pairs are checked by every schedule replay).
    #[test]
    fn l1_layout_is_the_costed_one(g in geometry(), rows in 1usize..40, channels in 1usize..40, in_channels in 1usize..40, rows_outer in prop::bool::ANY) {
        let t = tile::Tile {
            rows: rows.min(g.output[1]),
            channels: channels.min(g.output[0]),
            in_channels: if g.channelwise { channels.min(g.output[0]) } else { in_channels.min(g.input[0]) },
            order: if rows_outer && !g.channelwise { tile::Order::RowsOuter } else { tile::Order::ChannelsOuter },
        };
        let fp = tile::footprint(&g, &t);
        let lay = plan::layout::plain(&g, &t);
        prop_assert_eq!(plan::layout::plain_l1_bytes(&fp), lay.l1.bytes());
        prop_assert_eq!(tile::cost(&g, &t, &COST_MODEL_V1, tile::Homes::default()).l1_bytes, lay.l1.bytes());
        let l1 = &lay.l1;
        let mut slots: Vec<plan::layout::Slot> = l1.input.iter().chain(&l1.output).chain(&l1.weights[..l1.weight_slots]).chain(l1.acc.iter()).copied().filter(|s| s.bytes > 0).collect();
        slots.sort_by_key(|s| s.offset);
        for w in slots.windows(2) {
            prop_assert!(w[0].end() <= w[1].offset, "{:?} overlaps {:?}", w[0], w[1]);
        }
        prop_assert!(slots.last().is_none_or(|s| s.end() <= l1.bytes()));
    }

    /// The arena never overlaps buffers alive at the same step, and is never below the bound.
    #[test]
    fn arena_is_valid(spec in prop::collection::vec((1usize..5000, 0usize..30, 0usize..10), 0..40)) {
        let bufs: Vec<arena::Lifetime> = spec.iter().map(|&(size, start, len)| arena::Lifetime { size, start, end: start + len }).collect();
        let a = arena::place(&bufs);
        prop_assert!(arena::is_valid(&bufs, &a));
        prop_assert!(a.size >= arena::lower_bound(&bufs));
    }
}

/// Cost model v2 prices a 1x1 tile by its busiest core and what it repeats (`plan::core_split`):
/// a layer of 24 output channels over 4 x 16 outputs and 32 input channels costs its even share
/// in one tile of all 24 (3 whole groups, 2 chunks a row: every core busy alike, each pixel
/// packed once), more in tiles of 8 (each packs every pixel: 1.19 times), more again in tiles of
/// 12 (a group of 8 and 4 channels at 2.8 times the MAC loop: 1.39 times), and more in tiles of
/// half the input channels (the step path twice per output); v1 prices all alike. The solver,
/// free to choose, takes whole groups under v2.
#[test]
fn v2_prices_the_pointwise_split_between_the_cores() {
    let g = tile::Geometry {
        class: KernelClass::Pointwise,
        input: [32, 4, 16],
        in_bytes: 1,
        output: [24, 4, 16],
        out_bytes: 1,
        rows: tile::RowMap::Window {
            extent: 1,
            stride: 1,
        },
        channelwise: false,
        weights_per_pair: 1,
        params_per_channel: 9,
        work: 24 * 4 * 16 * 32,
        head: None,
        wide: false,
    };
    let base = g.compute_cycles(&COST_MODEL_V2);
    let by = |channels, in_channels| {
        g.tiled_compute_cycles(&COST_MODEL_V2, channels, 4, in_channels) / base
    };
    assert!((by(24, 32) - 1.0).abs() < 1e-9, "{}", by(24, 32));
    // per output: 29 / 64 x 32 MAC-loop instructions and 12 of the step path; per pixel the
    // packing, 17 / 8 x 32, shared by 24 channels (the layer) or 8 (a tile)
    let (step, out, pack) = (29.0 / 64.0 * 32.0, 12.0, 17.0 / 8.0 * 32.0);
    let want = (step + out + pack / 8.0) / (step + out + pack / 24.0);
    assert!((by(8, 32) - want).abs() < 1e-9, "{} {want}", by(8, 32));
    let twelve = (8.0 * (step + out) + 4.0 * (2.8 * step + out) + pack) / 12.0;
    let want = twelve / (step + out + pack / 24.0);
    assert!((by(12, 32) - want).abs() < 1e-9, "{} {want}", by(12, 32));
    assert!(
        by(24, 16) > by(24, 32),
        "an input-channel split repeats the step path"
    );
    for channels in [8, 12, 24] {
        assert_eq!(
            g.tiled_compute_cycles(&COST_MODEL_V1, channels, 4, 32),
            g.compute_cycles(&COST_MODEL_V1)
        );
    }
    let choice = tile::solve(&g, &COST_MODEL_V2, tile::Homes::default(), 4000).unwrap();
    assert_eq!(choice.tile.channels % 8, 0, "{:?}", choice.tile);
}

#[test]
fn arena_is_close_to_the_live_set_bound_on_random_lifetimes() {
    let mut state = 0x9E37_79B9u64;
    let mut next = |m: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % m as u64) as usize
    };
    let (mut sum_a, mut sum_b) = (0usize, 0usize);
    for _ in 0..50 {
        let bufs: Vec<arena::Lifetime> = (0..40)
            .map(|_| {
                let start = next(60);
                arena::Lifetime {
                    size: 256 * (1 + next(64)),
                    start,
                    end: start + next(8),
                }
            })
            .collect();
        let a = arena::place(&bufs);
        assert!(arena::is_valid(&bufs, &a));
        sum_a += a.size;
        sum_b += arena::lower_bound(&bufs);
    }
    let ratio = sum_a as f64 / sum_b as f64;
    eprintln!("random lifetimes: arena / live-set bound = {ratio:.3}");
    assert!(ratio < 1.15, "{ratio}");
}

use common::nanoflownet_q as nanoflownet;

#[test]
fn nanoflownet_plans_within_the_budgets_and_the_cost_targets() {
    let Some(q) = nanoflownet() else { return };
    let mut rows = Vec::new();
    for l2 in [30_000usize, 65_536, 131_072, 262_144, 524_288] {
        let budgets = Budgets {
            l2,
            ..Budgets::DEPLOYMENT
        };
        let t = std::time::Instant::now();
        let p = plan::plan(&q, &Target::gap8(budgets), plan::PlanOptions::default()).expect("plan");
        let apart = plan::plan(
            &q,
            &Target::gap8(budgets),
            plan::PlanOptions { fusion: false },
        )
        .expect("plan without fusion");
        let secs = t.elapsed().as_secs_f64();
        let tot = &p.totals;
        assert!(
            tot.l1_peak_bytes <= budgets.l1
                && tot.l2_peak_bytes <= budgets.l2
                && tot.l3_bytes <= budgets.l3
        );
        assert!(
            (tot.compute_bound_cycles - 5.74e6).abs() < 0.05e6,
            "compute bound {}",
            tot.compute_bound_cycles
        );
        let ratio = tot.cycles_est / tot.compute_bound_cycles;
        eprintln!(
            "L2 {l2:>7}: {:.0} cycles = {ratio:.3}x compute bound, {:.2} fps (cost model v1 estimate), L2 peak {} (arena {} vs bound {}), L3 traffic {} B, planned in {secs:.3} s",
            tot.cycles_est,
            tot.fps_est,
            tot.l2_peak_bytes,
            tot.l2_arena_bytes,
            tot.l2_lower_bound_bytes,
            tot.l3_traffic_bytes
        );
        eprintln!(
            "           without fusion {:.0} cycles = {:.3}x; fusion of {} pairs saves {:.1}%",
            apart.totals.cycles_est,
            apart.totals.cycles_est / tot.compute_bound_cycles,
            tot.fused_pairs,
            100.0 * (1.0 - tot.cycles_est / apart.totals.cycles_est)
        );
        assert!(
            tot.cycles_est <= apart.totals.cycles_est,
            "fusion made the plan slower"
        );
        rows.push((l2, ratio, tot.l2_arena_bytes, tot.l2_lower_bound_bytes));
        assert!(secs < 2.0, "planning took {secs} s");
    }
    assert!(
        rows[0].1 <= 1.35,
        "deployment budgets: {}x the compute bound",
        rows[0].1
    );
    assert!(
        rows[3].1 <= 1.10,
        "L2 = 256 KB: {}x the compute bound",
        rows[3].1
    );
    assert!(
        rows.windows(2).all(|w| w[1].1 <= w[0].1 + 1e-9),
        "more L2 never costs cycles: {rows:?}"
    );
    let (_, _, a, b) = rows[4];
    assert!(
        a as f64 <= 1.05 * b as f64,
        "L2 = 512 KB: arena {a} vs live-set bound {b}"
    );
}

#[test]
fn impossible_budgets_name_the_layer_and_the_smallest_budget() {
    let Some(shared) = common::shared() else {
        return;
    };
    let dir = common::temp_dir("impossible");
    let build = dir.join("b");
    let pair = &common::pairs(&shared)[0];
    let run = |flag: &str, value: &str| {
        common::nfc(&[
            "compile",
            shared.join("models/nanoflownet.onnx").to_str().unwrap(),
            "-o",
            build.to_str().unwrap(),
            "--calib",
            pair.to_str().unwrap(),
            "--input-norm",
            "128,128",
            "--plain-rounding",
            flag,
            value,
        ])
    };
    let (code, _, err) = run("--l1", "1000");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("layer '") && err.contains("--l1 "), "{err}");
    let needed: usize = err
        .rsplit("--l1 ")
        .next()
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        !build.join("report.json").exists() && !build.join("model.nfc.json").exists(),
        "a failed plan left files"
    );
    // the named budget is enough for that layer
    let (code, _, err2) = run("--l1", &needed.to_string());
    assert!(
        code == 0
            || !err2.contains(&err[err.find("layer '").unwrap()..err.find("' does").unwrap()]),
        "{err2}"
    );
    let (code, _, err) = run("--l2", "2000");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--l2 "), "{err}");
    // weights that do not fit L3: the error names L3, the bytes needed and the flag, and the
    // flag with that value is enough
    let (code, _, err) = run("--l3", "100000");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("L3 = 100000 B cannot hold the weight image") && err.contains("--l3 "),
        "{err}"
    );
    let needed = err
        .rsplit("--l3 ")
        .next()
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.parse::<usize>().ok())
        .unwrap();
    let (code, _, err) = run("--l3", &needed.to_string());
    assert_eq!(code, 0, "--l3 {needed}: {err}");
}

/// The schedule of every plan replays clean against its budgets and lifetimes.
#[test]
fn schedules_replay_clean() {
    let Some(q) = nanoflownet() else { return };
    for l2 in [30_000usize, 65_536, 131_072, 262_144] {
        for fusion in [true, false] {
            let p = plan::plan(
                &q,
                &Target::gap8(Budgets {
                    l2,
                    ..Budgets::DEPLOYMENT
                }),
                plan::PlanOptions { fusion },
            )
            .unwrap();
            let s = plan::schedule::build(&q, &p).unwrap();
            let errors = plan::schedule::violations(&q, &p, &s);
            let kernels = s
                .steps
                .iter()
                .filter(|st| matches!(st, plan::schedule::Step::Kernel { .. }))
                .count();
            eprintln!(
                "L2 {l2} fusion {fusion}: {} steps, {kernels} kernel calls, {} problems",
                s.steps.len(),
                errors.len()
            );
            assert!(
                errors.is_empty(),
                "L2 {l2} fusion {fusion}:\n{}",
                errors.join("\n")
            );
        }
    }
}

/// GAP8's HyperRAM driver runs a 2-D L3 transfer one line at a time, each line with its set-up:
/// cost model v2 prices every further line, and the tiler, planning with it, moves the shared
/// NanoFlowNet's spilled tensors in fewer lines than it does when lines are free, for no more
/// simulated cycles at that price.
#[test]
fn l3_two_d_transfers_are_priced_by_their_lines() {
    let cm = COST_MODEL_V2.clone();
    let one_run = cm.l3_cycles(1280, 1, 1);
    let lines = cm.l3_cycles(1280, 1, 32);
    assert!((lines - one_run - 31.0 * cm.l3_line_cycles).abs() < 1e-9);
    assert!(cm.l3_line_cycles > 0.0);
    let Some(q) = nanoflownet() else { return };
    let free = nfc::target::CostModel {
        l3_line_cycles: 0.0,
        ..cm.clone()
    };
    let plan_with = |cm: &nfc::target::CostModel| {
        let t = Target::gap8_with(Budgets::DEPLOYMENT, cm.clone());
        let p = plan::plan(&q, &t, plan::PlanOptions::default()).unwrap();
        let s = plan::schedule::build(&q, &p).unwrap();
        (p, s)
    };
    let (priced, priced_s) = plan_with(&cm);
    let (unpriced, unpriced_s) = plan_with(&free);
    let (_, lines_priced) = priced_s.l3_transfers();
    let (_, lines_free) = unpriced_s.l3_transfers();
    // the simulated cycles of both schedules at the price of a line
    let geos: Vec<_> = {
        let families = nfc::ops::classify_all(&q).unwrap();
        q.layers
            .iter()
            .zip(&families)
            .map(|(l, f)| nfc::ops::geometry(&q, l, f))
            .collect()
    };
    let sim = |s: &plan::schedule::Schedule| plan::simulate::run(&cm, &geos, s).cycles_sim;
    eprintln!(
        "deployment budgets: {lines_free} line transfers planned with lines free, {lines_priced} priced; \
         simulated at {} cycles a line: {:.0} and {:.0}",
        cm.l3_line_cycles,
        sim(&unpriced_s),
        sim(&priced_s)
    );
    assert!(lines_priced < lines_free, "{lines_priced} {lines_free}");
    assert!(sim(&priced_s) <= sim(&unpriced_s));
    assert!(priced.totals.l3_bytes > 0 && unpriced.totals.l3_bytes > 0);
}

/// `nfc compile` writes the plan files with the fields the report promises; `nfc report` prints
/// the table; `nfc sweep` writes its chart; `--no-fusion` plans layer by layer.
#[test]
fn compile_report_and_sweep_on_the_command_line() {
    let root = common::root();
    let model = root.join("examples/nanoflownet-s.onnx");
    let frames = root.join("examples/frames");
    let dir = common::temp_dir("plan-cli");
    let build = dir.join("b");
    let args = |extra: &[&str]| {
        let mut a = vec![
            "compile".to_string(),
            model.display().to_string(),
            "-o".into(),
            build.display().to_string(),
            "--calib".into(),
            frames.display().to_string(),
            "--input-norm".into(),
            "128,128".into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let run = |a: Vec<String>| common::nfc(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let (code, out, err) = run(args(&[]));
    assert_eq!(code, 0, "{err}");
    // cost model v3 by default, with frames/s at both L3 rates; v1 on request
    assert!(
        out.contains("gap8-cost-model-v3 estimate")
            && out.contains("frames/s at L3 0.17 B/cycle")
            && out.contains("frames/s at L3 0.87 B/cycle"),
        "{out}"
    );
    let (code, v1, err) = run(args(&["--cost-model", "v1", "--l3-rate", "0.5"]));
    assert_eq!(code, 0, "{err}");
    assert!(
        v1.contains("gap8-cost-model-v1, L3 0.5 B/cycle estimate"),
        "{v1}"
    );
    let (code, _, err) = run(args(&["--cost-model", "v9"]));
    assert!(
        code == 2 && err.contains("v1") && err.contains("v2") && err.contains("v3"),
        "{err}"
    );
    // an --int16 tensor that a fused Relu replaced: the error names the tensor to use
    let (code, _, err) = run(args(&["--int16", "conv_3_out"]));
    assert!(
        code == 2 && err.contains("(Relu)") && err.contains("'relu_4_out'"),
        "{err}"
    );
    for f in [
        "model.nfc.json",
        "quant.txt",
        "report.json",
        "report.txt",
        "memory.svg",
        "schedule.json",
    ] {
        assert!(build.join(f).is_file(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(build.join("report.json")).unwrap()).unwrap();
    for key in [
        "l1_peak_bytes",
        "l2_peak_bytes",
        "l3_bytes",
        "l3_traffic_bytes",
        "macs",
        "compute_bound_cycles",
        "cycles_est",
        "fps_est",
        "cost_model",
    ] {
        assert!(!report["totals"][key].is_null(), "totals.{key} missing");
    }
    let layer = &report["layers"][5];
    for key in [
        "op",
        "input",
        "output",
        "macs",
        "tiles",
        "l1_bytes",
        "l2_bytes",
        "l3_traffic_bytes",
        "l2_l1_traffic_bytes",
        "cycles_est",
        "binding",
    ] {
        assert!(layer.get(key).is_some(), "layer field {key} missing");
    }
    assert_eq!(report["totals"]["macs"], 10_158_112);
    let fused = report["totals"]["fused_pairs"].as_u64().unwrap();
    assert!(fused > 0);
    // the plan and the schedule read back typed, and write out the same bytes again
    let text = std::fs::read_to_string(build.join("report.json")).unwrap();
    let typed: plan::Report = serde_json::from_str(&text).unwrap();
    let again = serde_json::to_string_pretty(&typed.plan).unwrap();
    assert_eq!(again, text);
    let pairs = typed.plan.layers.iter().enumerate();
    for (i, l) in pairs.filter(|(_, l)| l.fused_tile.is_some()) {
        let dw = l
            .fused_with
            .expect("a fused pointwise layer names its depthwise layer");
        assert_eq!(typed.plan.layers[dw].fused_with, Some(i), "layer {i}");
    }
    let text = std::fs::read_to_string(build.join("schedule.json")).unwrap();
    let schedule: plan::schedule::Schedule = serde_json::from_str(&text).unwrap();
    assert_eq!(serde_json::to_string(&schedule).unwrap(), text);
    // the report's micro-DMA work is the schedule's, a 2-D transfer counted by its lines
    let micro: Vec<u64> = schedule
        .steps
        .iter()
        .filter_map(|s| match s {
            plan::schedule::Step::Dma {
                engine: plan::schedule::Engine::Micro,
                strides,
                ..
            } => Some(strides.chunks as u64),
            _ => None,
        })
        .collect();
    assert_eq!(typed.plan.totals.l3_transfers, micro.len() as u64);
    assert_eq!(
        typed.plan.totals.l3_line_transfers,
        micro.iter().sum::<u64>()
    );
    assert!(typed.plan.totals.l3_line_transfers > typed.plan.totals.l3_transfers);
    let (code, table, err) = common::nfc(&["report", build.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(
        table.contains("compute bound") && table.contains("L2 peak"),
        "{table}"
    );
    // without fusion
    let (code, _, err) = run(args(&["--no-fusion"]));
    assert_eq!(code, 0, "{err}");
    let apart: serde_json::Value =
        serde_json::from_slice(&std::fs::read(build.join("report.json")).unwrap()).unwrap();
    assert_eq!(apart["totals"]["fused_pairs"], 0);
    assert!(
        apart["totals"]["cycles_est"].as_f64().unwrap()
            >= report["totals"]["cycles_est"].as_f64().unwrap()
    );
    // the sweep
    let svg = dir.join("sweep.svg");
    let (code, out, err) = common::nfc(&[
        "sweep",
        model.to_str().unwrap(),
        "--calib",
        frames.to_str().unwrap(),
        "--input-norm",
        "128,128",
        "--l2",
        "30000:90000:3",
        "-o",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        out.lines()
            .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
            .count(),
        3,
        "{out}"
    );
    assert!(
        std::fs::read_to_string(&svg)
            .unwrap()
            .matches("<circle")
            .count()
            == 3
    );
    let (code, _, err) = common::nfc(&[
        "sweep",
        model.to_str().unwrap(),
        "--calib",
        frames.to_str().unwrap(),
        "--l2",
        "9:3:2",
    ]);
    assert_eq!(code, 2, "{err}");
}

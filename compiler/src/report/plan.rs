//! The memory-budget report of a plan: `report.json` (the plan itself, for programs) and
//! `report.txt` (the same as a table, for people).

use crate::plan::{Plan, tile::Binding};

use super::inspect::{grouped, name_width};

/// The plan as a readable table.
pub fn to_text(p: &Plan) -> String {
    let t = &p.totals;
    let b = &p.target.budgets;
    let mut s = format!(
        "nfc plan for {} (L1 {} B, L2 {} B, L3 {} B), {}\n\
         estimates are the cost model's, not measurements: the paper's 5.57 frames/s on the chip includes camera capture and CNN_Lib kernels\n\n",
        p.target.name,
        grouped(b.l1 as u64),
        grouped(b.l2 as u64),
        grouped(b.l3 as u64),
        t.cost_model
    );
    let w = name_width(p.layers.iter().map(|l| l.name.as_str()));
    s.push_str(&format!(
        "{:>3}  {:<w$}  {:<13} {:<14} {:>11} {:<17} {:>5} {:>7} {:>7} {:>10} {:>10} {:>10} {:>10} {:<5} {}\n",
        "#", "layer", "op", "output", "MACs", "tile r x c x k", "tiles", "L1 B", "L2 B", "L3 traffic", "L2-L1", "cycles", "simulated", "homes", "bound"
    ));
    for (i, l) in p.layers.iter().enumerate() {
        let tile = match (&l.tile, &l.fused_tile, &l.fused_with) {
            (Some(t), _, _) => format!(
                "{}x{}x{}{}",
                t.rows,
                t.channels,
                t.in_channels,
                if t.order == crate::plan::tile::Order::RowsOuter {
                    " R"
                } else {
                    ""
                }
            ),
            (None, Some(f), _) => format!("fused {}x{}", f.rows, f.channels),
            (None, None, Some(next)) => format!("in {}", p.layers[*next].name),
            (None, None, None) => "aliasing".to_string(),
        };
        let homes = format!(
            "{}{}",
            if l.homes.input_l3 { "3" } else { "2" },
            if l.homes.output_l3 { "3" } else { "2" }
        );
        let bound = match l.binding {
            None => "-",
            Some(Binding::L1Capacity) => "L1 capacity",
            Some(Binding::Compute) => "compute",
            Some(Binding::ClusterDma) => "L2-L1 DMA",
            Some(Binding::L3Traffic) => "L3 traffic",
        };
        s.push_str(&format!(
            "{:>3}  {:<w$}  {:<13} {:<14} {:>11} {:<17} {:>5} {:>7} {:>7} {:>10} {:>10} {:>10} {:>10} {:<5} {}\n",
            i,
            l.name,
            l.op,
            format!("{}x{}x{}", l.output[0], l.output[1], l.output[2]),
            grouped(l.macs),
            tile,
            l.tiles,
            grouped(l.l1_bytes as u64),
            grouped(l.l2_bytes as u64),
            grouped(l.l3_traffic_bytes),
            grouped(l.l2_l1_traffic_bytes),
            grouped(l.cycles_est.round() as u64),
            grouped(l.cycles_sim.round() as u64),
            homes,
            bound
        ));
    }
    s.push_str(&format!(
        "\nhomes: input/output in L2 (2) or L3 (3). tile: rows x channels x input channels (R: rows-outer loop);\n\
         cycles: the per-layer estimate the tiler minimises; simulated: the layer's emitted steps, overlapped as the runtime runs them;\n\
         fused RxC: a depthwise -> pointwise pair on one L1 tile of R rows and C pointwise channels;\n\
         in X: computed on layer X's tiles (a fused pair's depthwise layer, or an elementwise chain's head), its output never leaving L1.\n\
         Spilled to L3: {}\nFused pairs and chains: {} (saving {} cycles against planning them apart)\n\n",
        if p.spilled.is_empty() { "nothing".to_string() } else { p.spilled.join(", ") },
        p.totals.fused_pairs,
        grouped(p.totals.fusion_saved_cycles.round() as u64)
    ));
    s.push_str(&format!(
        "L1 peak         {} B of {}\n\
         L2 peak         {} B of {} (arena {} B, live-set lower bound {} B, L3 staging {} B)\n\
         L3              {} B (spilled activations and the weight image), {} B of traffic per inference in {} micro-DMA transfers, {} line transfers as GAP8's driver runs a 2-D transfer\n\
         caller buffers  {} B ({}), not in the L2 budget\n\
         cluster stacks  {} B on core 0 and {} B on each other core, in L1 beside the budget (the GAP8 application's task)\n\
         MACs            {}\n\
         compute bound   {} cycles\n\
         estimate        {} cycles = {:.2}x the compute bound, {:.2} frames/s at 230 MHz ({} estimate)\n\
         simulated       {} cycles = {:.2}x the compute bound, {:.2} frames/s: the emitted schedule on the cores, the cluster DMA and the micro-DMA\n\
         serial          {} cycles = {:.2}x the compute bound: the same steps with nothing overlapped\n",
        grouped(t.l1_peak_bytes as u64),
        grouped(b.l1 as u64),
        grouped(t.l2_peak_bytes as u64),
        grouped(b.l2 as u64),
        grouped(t.l2_arena_bytes as u64),
        grouped(t.l2_lower_bound_bytes as u64),
        grouped(t.l2_staging_bytes as u64),
        grouped(t.l3_bytes as u64),
        grouped(t.l3_traffic_bytes),
        grouped(t.l3_transfers),
        grouped(t.l3_line_transfers),
        grouped(t.io_bytes as u64),
        p.io.iter().map(|b| format!("{} {} B", b.name, grouped(b.bytes as u64))).collect::<Vec<_>>().join(", "),
        grouped(crate::target::CLUSTER_STACKS.master as u64),
        grouped(crate::target::CLUSTER_STACKS.other as u64),
        grouped(t.macs),
        grouped(t.compute_bound_cycles.round() as u64),
        grouped(t.cycles_est.round() as u64),
        t.cycles_est / t.compute_bound_cycles.max(1.0),
        t.fps_est,
        t.cost_model,
        grouped(t.cycles_sim.round() as u64),
        t.cycles_sim / t.compute_bound_cycles.max(1.0),
        p.target.cost.fps(t.cycles_sim),
        grouped(t.cycles_serial.round() as u64),
        t.cycles_serial / t.compute_bound_cycles.max(1.0),
    ));
    for &(rate, cycles) in &t.cycles_sim_at_l3 {
        s.push_str(&format!(
            "at L3 {rate} B/cycle {} cycles simulated, {:.2} frames/s\n",
            grouped(cycles.round() as u64),
            p.target.cost.fps(cycles)
        ));
    }
    s
}

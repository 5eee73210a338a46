//! Small, dependency-free SVG charts for the reports (deterministic text output).

use crate::plan::Plan;

use super::inspect::grouped;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// One panel of bars (one per layer) with a budget line.
fn bars(
    out: &mut String,
    y0: f64,
    height: f64,
    title: &str,
    values: &[(String, usize)],
    budget: Option<usize>,
    color: &str,
) {
    let width = 1000.0;
    let left = 80.0;
    let top_value = values
        .iter()
        .map(|v| v.1)
        .max()
        .unwrap_or(0)
        .max(budget.unwrap_or(0))
        .max(1) as f64;
    let bw = (width - left - 20.0) / values.len().max(1) as f64;
    out.push_str(&format!(
        "<text x=\"{left}\" y=\"{:.1}\" font-size=\"14\">{}</text>\n",
        y0 - 6.0,
        esc(title)
    ));
    out.push_str(&format!(
        "<line x1=\"{left}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#444\"/>\n",
        y0 + height,
        width - 20.0,
        y0 + height
    ));
    for (i, (name, v)) in values.iter().enumerate() {
        let h = *v as f64 / top_value * height;
        out.push_str(&format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{color}\"><title>{}: {} B</title></rect>\n",
            left + i as f64 * bw,
            y0 + height - h,
            (bw - 1.0).max(0.5),
            h,
            esc(name),
            grouped(*v as u64)
        ));
    }
    if let Some(b) = budget {
        let y = y0 + height - b as f64 / top_value * height;
        out.push_str(&format!(
            "<line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#c00\" stroke-dasharray=\"4 3\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" fill=\"#c00\" text-anchor=\"end\">budget {}</text>\n",
            width - 20.0,
            width - 20.0,
            y - 3.0,
            grouped(b as u64)
        ));
    }
    out.push_str(&format!(
        "<text x=\"4\" y=\"{:.1}\" font-size=\"11\">{}</text>\n",
        y0 + 10.0,
        grouped(top_value as u64)
    ));
    out.push_str(&format!(
        "<text x=\"4\" y=\"{:.1}\" font-size=\"11\">0</text>\n",
        y0 + height
    ));
}

/// L2 and L3 occupancy over the schedule, one bar per layer.
pub fn memory(p: &Plan) -> String {
    let mut s = String::from(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"1000\" height=\"460\" font-family=\"sans-serif\">\n",
    );
    s.push_str("<rect width=\"1000\" height=\"460\" fill=\"white\"/>\n");
    let staging = p.totals.l2_staging_bytes;
    let l2: Vec<(String, usize)> = p
        .layers
        .iter()
        .map(|l| (l.name.clone(), l.l2_bytes + staging))
        .collect();
    let l3: Vec<(String, usize)> = p
        .layers
        .iter()
        .map(|l| (l.name.clone(), l.l3_live_bytes))
        .collect();
    bars(
        &mut s,
        30.0,
        170.0,
        "L2 in use per layer: arena buffers alive + L3 staging (bytes)",
        &l2,
        Some(p.target.budgets.l2),
        "#3a7bd5",
    );
    bars(
        &mut s,
        250.0,
        170.0,
        "L3 HyperRAM: spilled activations alive per layer (bytes; the weight image is extra)",
        &l3,
        None,
        "#e08a1e",
    );
    s.push_str(&format!(
        "<text x=\"80\" y=\"450\" font-size=\"11\">{} layers in schedule order; {} cost model estimate {} cycles</text>\n",
        p.layers.len(),
        esc(&p.totals.cost_model),
        grouped(p.totals.cycles_est.round() as u64)
    ));
    s.push_str("</svg>\n");
    s
}

/// Estimated frames/s against the L2 budget (`points`: L2 bytes, frames/s, cycles ratio).
pub fn sweep(points: &[(usize, f64, f64)]) -> String {
    let (w, h, left, bottom) = (800.0, 400.0, 70.0, 50.0);
    let xmax = points.iter().map(|p| p.0).max().unwrap_or(1) as f64;
    let xmin = points.iter().map(|p| p.0).min().unwrap_or(0) as f64;
    let ymax = points.iter().map(|p| p.1).fold(0.0, f64::max).max(1e-9) * 1.1;
    let x = |v: f64| left + (v - xmin) / (xmax - xmin).max(1.0) * (w - left - 20.0);
    let y = |v: f64| h - bottom - v / ymax * (h - bottom - 30.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\">\n<rect width=\"{w}\" height=\"{h}\" fill=\"white\"/>\n"
    );
    s.push_str("<text x=\"70\" y=\"20\" font-size=\"14\">Estimated frames/s against the L2 budget (cost model v1 estimate, not a measurement)</text>\n");
    s.push_str(&format!(
        "<line x1=\"{left}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#444\"/>\n",
        h - bottom,
        w - 20.0,
        h - bottom
    ));
    s.push_str(&format!(
        "<line x1=\"{left}\" y1=\"30\" x2=\"{left}\" y2=\"{:.1}\" stroke=\"#444\"/>\n",
        h - bottom
    ));
    let path: Vec<String> = points
        .iter()
        .map(|p| format!("{:.1},{:.1}", x(p.0 as f64), y(p.1)))
        .collect();
    s.push_str(&format!(
        "<polyline points=\"{}\" fill=\"none\" stroke=\"#3a7bd5\" stroke-width=\"2\"/>\n",
        path.join(" ")
    ));
    for p in points {
        s.push_str(&format!(
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"#3a7bd5\"><title>L2 {} B: {:.2} frames/s ({:.3}x compute bound)</title></circle>\n",
            x(p.0 as f64),
            y(p.1),
            grouped(p.0 as u64),
            p.1,
            p.2
        ));
    }
    s.push_str(&format!(
        "<text x=\"{left}\" y=\"{:.1}\" font-size=\"11\">{}</text>\n",
        h - 30.0,
        grouped(xmin as u64)
    ));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"end\">{} B of L2</text>\n",
        w - 20.0,
        h - 30.0,
        grouped(xmax as u64)
    ));
    s.push_str(&format!(
        "<text x=\"4\" y=\"40\" font-size=\"11\">{:.1} fps</text>\n",
        ymax
    ));
    s.push_str("</svg>\n");
    s
}

/// The simulated timeline of the emitted schedule: the cluster's cores, the cluster DMA and the
/// micro-DMA over one inference, with the layer boundaries (`timeline.svg`).
pub fn timeline(p: &Plan, t: &crate::plan::simulate::Timing) -> String {
    use crate::plan::simulate::Resource;
    let (width, left, right) = (1400.0, 110.0, 20.0);
    let span = t.cycles_sim.max(1.0);
    let x = |c: f64| left + c / span * (width - left - right);
    let lanes = [
        (Resource::Cores, "cores (kernels)", "#3a7bd5"),
        (Resource::ClusterDma, "cluster DMA", "#2e9e5b"),
        (Resource::MicroDma, "micro-DMA", "#e08a1e"),
    ];
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"190\" font-family=\"sans-serif\">\n<rect width=\"{width}\" height=\"190\" fill=\"white\"/>\n"
    );
    s.push_str(&format!(
        "<text x=\"{left}\" y=\"18\" font-size=\"14\">simulated schedule: {} cycles ({} serial, {} estimated), {}</text>\n",
        grouped(t.cycles_sim.round() as u64),
        grouped(t.cycles_serial.round() as u64),
        grouped(p.totals.cycles_est.round() as u64),
        esc(&p.totals.cost_model)
    ));
    // layer boundaries: every layer is a barrier, so layer l starts where the ones before end
    let mut at = 0.0;
    for (l, d) in p.layers.iter().zip(&t.layer_sim) {
        if *d > 0.0 {
            s.push_str(&format!(
                "<line x1=\"{0:.1}\" y1=\"28\" x2=\"{0:.1}\" y2=\"160\" stroke=\"#ddd\"><title>{1}</title></line>\n",
                x(at),
                esc(&l.name)
            ));
        }
        at += d;
    }
    for (i, (resource, name, color)) in lanes.iter().enumerate() {
        let y = 36.0 + i as f64 * 40.0;
        s.push_str(&format!(
            "<text x=\"4\" y=\"{:.1}\" font-size=\"12\">{name}</text>\n",
            y + 18.0
        ));
        // busy intervals closer than half a pixel are drawn as one
        let mut run: Option<(f64, f64, f64)> = None;
        let flush = |s: &mut String, r: (f64, f64, f64)| {
            s.push_str(&format!(
                "<rect x=\"{:.1}\" y=\"{y:.1}\" width=\"{:.2}\" height=\"28\" fill=\"{color}\"><title>{} busy cycles</title></rect>\n",
                x(r.0),
                (x(r.1) - x(r.0)).max(0.3),
                grouped(r.2.round() as u64)
            ));
        };
        let half_px = 0.5 * span / (width - left - right);
        for b in t.busy.iter().filter(|b| b.resource == *resource) {
            run = match run {
                Some((a, e, busy)) if b.start - e <= half_px => {
                    Some((a, b.end.max(e), busy + b.end - b.start))
                }
                Some(r) => {
                    flush(&mut s, r);
                    Some((b.start, b.end, b.end - b.start))
                }
                None => Some((b.start, b.end, b.end - b.start)),
            };
        }
        if let Some(r) = run {
            flush(&mut s, r);
        }
    }
    s.push_str(&format!(
        "<text x=\"{left}\" y=\"180\" font-size=\"11\">0 to {} cycles; grey lines: layer boundaries (hover for names); each lane runs one thing at a time</text>\n</svg>\n",
        grouped(t.cycles_sim.round() as u64)
    ));
    s
}

use nfc::plan::{self, simulate::Resource};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let q = nfc::quant::QGraph::load(std::path::Path::new(&a[1])).unwrap();
    let r: nfc::plan::Report = serde_json::from_str(&std::fs::read_to_string(&a[2]).unwrap()).unwrap();
    let s: plan::schedule::Schedule = serde_json::from_str(&std::fs::read_to_string(&a[3]).unwrap()).unwrap();
    let layer: usize = a[4].parse().unwrap();
    let t = plan::simulate::simulate(&q, &r.plan, &s).unwrap();
    let (lo, hi) = (s.layer_start[layer], s.layer_start.get(layer + 1).copied().unwrap_or(s.steps.len()));
    let mut prev_end = None;
    for b in t.busy.iter().filter(|b| b.step >= lo && b.step < hi) {
        let idle = if b.resource == Resource::Cores { prev_end.map(|p: f64| b.start - p) } else { None };
        if b.resource == Resource::Cores { prev_end = Some(b.end); }
        println!("{:5} {:?} {:.0}..{:.0} ({:.0}) idle {:?}", b.step, b.resource, b.start, b.end, b.end - b.start, idle.map(|x| x.round()));
    }
}

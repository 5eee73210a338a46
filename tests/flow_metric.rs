//! The flow metric reproduces the figures ../shared/README.md gives: the float model's mean EPE
//! over the 16 pairs is 0.87 px, predicting zero flow gives 4.70 px.

mod common;

use nfc::report::flow;

#[test]
fn float_epe_and_zero_flow_epe_match_the_shared_readme() {
    let Some(shared) = common::shared() else {
        return;
    };
    let (mut float_sum, mut zero_sum) = (0.0, 0.0);
    let pairs = common::pairs(&shared);
    for pair in &pairs {
        let truth = flow::read_flo(&pair.join("flow_gt.flo")).unwrap();
        let reference = nfc::io::npy::read(&pair.join("flow_ref.npy")).unwrap();
        float_sum += flow::epe(&flow::to_pixels(&reference, 160, 112).unwrap(), &truth).unwrap();
        let zero = flow::Flow {
            width: 160,
            height: 112,
            uv: vec![0.0; 160 * 112 * 2],
        };
        zero_sum += flow::epe(&zero, &truth).unwrap();
    }
    let (f, z) = (
        float_sum / pairs.len() as f64,
        zero_sum / pairs.len() as f64,
    );
    eprintln!("float EPE {f:.3} px, zero-flow EPE {z:.3} px");
    assert!((f - 0.87).abs() < 0.01, "float EPE {f}");
    assert!((z - 4.70).abs() < 0.01, "zero EPE {z}");
}

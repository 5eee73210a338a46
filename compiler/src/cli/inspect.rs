//! `nfc inspect`.

use std::path::Path;

use super::ModelArgs;
use crate::report::inspect;

/// Prints the layer table (or JSON) of a model.
pub fn inspect(model: &Path, json: bool, args: &ModelArgs) -> anyhow::Result<()> {
    let g = crate::load_model(model, &args.import_options())?;
    let ins = inspect::inspect(&g);
    if json {
        println!("{}", serde_json::to_string_pretty(&ins)?);
    } else {
        print!("{}", inspect::to_text(&ins));
    }
    Ok(())
}

//! `nfc run`: the float interpreter on files.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use super::ModelArgs;
use crate::io::{self, InputNorm};

/// Runs a model on the given input files and writes its outputs.
pub fn run(
    model: &Path,
    inputs: &[(String, PathBuf)],
    output: &Path,
    norm: InputNorm,
    dump: Option<&Path>,
    args: &ModelArgs,
) -> anyhow::Result<()> {
    let g = crate::load_model(model, &args.import_options())?;
    let mut tensors = Vec::new();
    for &id in &g.inputs {
        let v = g.value(id);
        let matching: Vec<_> = inputs.iter().filter(|(n, _)| *n == v.name).collect();
        let file = match matching.as_slice() {
            [(_, f)] => f,
            [] => bail!(
                "{}: input '{}' ({:?}) is not given: add --input {}=FILE",
                model.display(),
                v.name,
                v.shape,
                v.name
            ),
            _ => bail!("input '{}' is given more than once", v.name),
        };
        tensors.push(io::read_input(file, &v.shape, norm)?);
    }
    if let Some((n, _)) = inputs
        .iter()
        .find(|(n, _)| !g.inputs.iter().any(|&id| g.value(id).name == *n))
    {
        let names: Vec<_> = g
            .inputs
            .iter()
            .map(|&id| g.value(id).name.clone())
            .collect();
        bail!(
            "{}: the model has no input '{n}' (its inputs: {})",
            model.display(),
            names.join(", ")
        );
    }
    if let Some(dir) = dump {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut dump_error = None;
    let outs = crate::interp::run_observed(&g, &tensors, |id, t| {
        if let Some(dir) = dump
            && dump_error.is_none()
        {
            let path = dir.join(format!("{}.npy", sanitize(&g.value(id).name)));
            dump_error = io::npy::write_f32(&path, t).err();
        }
    })?;
    if let Some(e) = dump_error {
        return Err(e.into());
    }
    if outs.len() == 1 && !output.is_dir() {
        io::npy::write_f32(output, &outs[0])?;
    } else {
        std::fs::create_dir_all(output)
            .with_context(|| format!("creating {}", output.display()))?;
        for (&id, t) in g.outputs.iter().zip(&outs) {
            io::npy::write_f32(
                &output.join(format!("{}.npy", sanitize(&g.value(id).name))),
                t,
            )?;
        }
    }
    Ok(())
}

/// A tensor name as a file name: path separators and odd characters become '_'.
fn sanitize(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Finds the file for each graph input among `NAME=FILE` arguments.
fn match_inputs<'a>(
    what: &Path,
    names: &[String],
    inputs: &'a [(String, PathBuf)],
) -> anyhow::Result<Vec<&'a PathBuf>> {
    if let Some((n, _)) = inputs.iter().find(|(n, _)| !names.contains(n)) {
        bail!(
            "{}: there is no input '{n}' (its inputs: {})",
            what.display(),
            names.join(", ")
        );
    }
    names
        .iter()
        .map(|name| {
            let matching: Vec<_> = inputs.iter().filter(|(n, _)| n == name).collect();
            match matching.as_slice() {
                [(_, f)] => Ok(f),
                [] => bail!(
                    "{}: input '{name}' is not given: add --input {name}=FILE",
                    what.display()
                ),
                _ => bail!("input '{name}' is given more than once"),
            }
        })
        .collect()
}

/// Runs a build with the integer interpreter; writes dequantized float32, or the codes with `raw`.
/// With `dump`, every layer's output too, named after its float value as `run` on the model
/// names them, so that the two dumps compare file by file.
pub fn run_build(
    build: &Path,
    inputs: &[(String, PathBuf)],
    output: &Path,
    norm: Option<InputNorm>,
    raw: bool,
    dump: Option<&Path>,
) -> anyhow::Result<()> {
    let q = crate::quant::QGraph::load(&super::compile::build_model_file(build))?;
    let norm = norm.or(q.input_norm).unwrap_or_default();
    let names: Vec<String> = q
        .inputs
        .iter()
        .map(|&i| q.tensors[i].name.clone())
        .collect();
    let files = match_inputs(build, &names, inputs)?;
    let tensors = files
        .iter()
        .zip(&q.inputs)
        .map(|(f, &i)| io::read_input(f, &q.tensors[i].shape, norm))
        .collect::<crate::Result<Vec<_>>>()?;
    let write_tensor = |path: &Path, id: usize, codes: &[i32]| -> crate::Result<()> {
        if raw {
            let t = &q.tensors[id];
            io::npy::write_codes(path, &t.shape, t.qtype, codes)
        } else {
            io::npy::write_f32(path, &crate::quant::interp::dequantize(&q, id, codes))
        }
    };
    if let Some(dir) = dump {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let codes = tensors
        .iter()
        .enumerate()
        .map(|(k, t)| crate::quant::interp::quantize_input(&q, k, t))
        .collect::<crate::Result<Vec<_>>>()?;
    let mut dump_error = None;
    let outs = crate::quant::interp::run_codes(&q, codes, |id, y| {
        if let Some(dir) = dump
            && dump_error.is_none()
        {
            let path = dir.join(format!("{}.npy", sanitize(&q.tensors[id].name)));
            dump_error = write_tensor(&path, id, y).err();
        }
    })?;
    if let Some(e) = dump_error {
        return Err(e.into());
    }
    let write = |path: &Path, k: usize| write_tensor(path, q.outputs[k], &outs[k]);
    if outs.len() == 1 && !output.is_dir() {
        write(output, 0)?;
    } else {
        std::fs::create_dir_all(output)
            .with_context(|| format!("creating {}", output.display()))?;
        for k in 0..outs.len() {
            write(
                &output.join(format!("{}.npy", sanitize(&q.tensors[q.outputs[k]].name))),
                k,
            )?;
        }
    }
    Ok(())
}

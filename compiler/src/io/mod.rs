//! Reading network inputs and writing outputs: .npy tensors, PGM/PNG images, sample folders.

pub mod image;
pub mod npy;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::ir::Tensor;

/// How image pixels become input values: x = (pixel - mean) / scale.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputNorm {
    /// subtracted from the pixel
    pub mean: f32,
    /// divides the difference
    pub scale: f32,
}

impl Default for InputNorm {
    /// Raw pixel values (0..255), no normalisation.
    fn default() -> InputNorm {
        InputNorm {
            mean: 0.0,
            scale: 1.0,
        }
    }
}

impl std::str::FromStr for InputNorm {
    type Err = String;
    /// Parses `M,S`, e.g. `128,128`.
    fn from_str(s: &str) -> Result<InputNorm, String> {
        let (m, sc) = s
            .split_once(',')
            .ok_or_else(|| format!("'{s}' is not M,S (for example 128,128)"))?;
        let mean: f32 = m
            .trim()
            .parse()
            .map_err(|_| format!("'{m}' is not a number"))?;
        let scale: f32 = sc
            .trim()
            .parse()
            .map_err(|_| format!("'{sc}' is not a number"))?;
        if !(scale.is_finite() && scale != 0.0 && mean.is_finite()) {
            return Err(format!("'{s}': the scale must be a non-zero number"));
        }
        Ok(InputNorm { mean, scale })
    }
}

/// Extensions a sample file may have, in the order they are looked for.
pub const INPUT_EXTENSIONS: &[&str] = &["npy", "pgm", "png"];

/// Reads an 8-bit grayscale image (PGM or PNG by extension).
pub fn read_image(path: &Path) -> Result<image::Gray> {
    match extension(path).as_str() {
        "pgm" => image::read_pgm(path),
        "png" => image::read_png(path),
        other => Err(Error::Data {
            path: path.into(),
            msg: format!("'.{other}' is not an image format nfc reads (pgm, png)"),
        }),
    }
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Reads one input tensor for a graph input of shape `shape`: a .npy array of that shape (or one
/// that differs only by axes of size 1), or an image that becomes `[N=1, C=1, H, W]` normalised
/// by `norm`.
pub fn read_input(path: &Path, shape: &[usize], norm: InputNorm) -> Result<Tensor> {
    let data_err = |msg: String| Error::Data {
        path: path.into(),
        msg,
    };
    let t = match extension(path).as_str() {
        "npy" => {
            let t = npy::read(path)?;
            let t = if t.dtype() == crate::ir::DType::F32 {
                t
            } else {
                Tensor::f32(t.shape.clone(), t.to_f32_vec())
            };
            // only axes of size 1 may differ: the same element count in another order (an NHWC
            // array for an NCHW input) would be read as the wrong pixels
            let long_axes = |s: &[usize]| s.iter().copied().filter(|&d| d != 1).collect::<Vec<_>>();
            if t.shape != shape && long_axes(&t.shape) == long_axes(shape) {
                t.reshaped(shape.to_vec())
            } else {
                t
            }
        }
        "pgm" | "png" => {
            let img = read_image(path)?;
            let want = match shape {
                [1, 1, h, w] => (*w, *h),
                _ => {
                    return Err(data_err(format!(
                        "an image can only feed an input of shape [1, 1, H, W]; this input is {shape:?}"
                    )));
                }
            };
            if (img.width, img.height) != want {
                return Err(data_err(format!(
                    "the image is {}x{}, the input needs {}x{} (width x height)",
                    img.width, img.height, want.0, want.1
                )));
            }
            let v = img
                .pixels
                .iter()
                .map(|&p| (p as f32 - norm.mean) / norm.scale)
                .collect();
            Tensor::f32(shape.to_vec(), v)
        }
        other => {
            return Err(data_err(format!(
                "'.{other}' is not an input format nfc reads (npy, pgm, png)"
            )));
        }
    };
    if t.shape != shape {
        let nhwc = matches!((&t.shape[..], shape), ([n, h, w, c], [n2, c2, h2, w2])
            if (n, c, h, w) == (n2, c2, h2, w2));
        let hint = if nhwc {
            " (nfc takes 4-D inputs as NCHW, a channels-last model's too: transpose the NHWC array to [N, C, H, W])"
        } else {
            ""
        };
        return Err(data_err(format!(
            "the tensor has shape {:?}, the input needs {shape:?}{hint}",
            t.shape
        )));
    }
    Ok(t)
}

/// The file for graph input `name` in a sample folder (`name.npy`, `name.pgm` or `name.png`).
pub fn sample_file(dir: &Path, name: &str) -> Result<PathBuf> {
    INPUT_EXTENSIONS
        .iter()
        .map(|ext| dir.join(format!("{name}.{ext}")))
        .find(|p| p.is_file())
        .ok_or_else(|| Error::Data {
            path: dir.into(),
            msg: format!(
                "no file for input '{name}' (looked for {name}.npy, {name}.pgm, {name}.png)"
            ),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An array may differ from the input's shape by axes of size 1 only: the same elements in
    /// another order (an NHWC array for an NCHW input) are an error that says to transpose.
    #[test]
    fn an_array_of_another_layout_is_refused() {
        let dir = std::env::temp_dir().join(format!("nfc-io-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = |name: &str, shape: &[usize]| {
            let path = dir.join(name);
            let t = Tensor::f32(
                shape.to_vec(),
                (0..crate::ir::numel(shape)).map(|i| i as f32).collect(),
            );
            npy::write_f32(&path, &t).unwrap();
            path
        };
        let norm = InputNorm::default();
        let squeezed = read_input(&file("hw.npy", &[4, 6]), &[1, 1, 4, 6], norm).unwrap();
        assert_eq!(squeezed.shape, [1, 1, 4, 6]);
        let e = read_input(&file("nhwc.npy", &[1, 4, 6, 3]), &[1, 3, 4, 6], norm)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("nhwc.npy") && e.contains("[1, 4, 6, 3]") && e.contains("[1, 3, 4, 6]"),
            "{e}"
        );
        assert!(e.contains("transpose the NHWC array"), "{e}");
        let e = read_input(&file("flat.npy", &[72]), &[1, 3, 4, 6], norm)
            .unwrap_err()
            .to_string();
        assert!(e.contains("[72]") && !e.contains("NHWC"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! 8-bit grayscale images (binary PGM and PNG) as network inputs.

use std::path::Path;

use crate::error::{Error, Result};

/// A grayscale image: `width * height` bytes, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Gray {
    /// columns
    pub width: usize,
    /// rows
    pub height: usize,
    /// pixels, row-major
    pub pixels: Vec<u8>,
}

/// Largest image side nfc reads: far above camera frames for an MCU, and a bound on allocation.
const MAX_SIDE: usize = 1 << 14;

/// Reads a binary PGM (`P5`, maxval 255).
pub fn read_pgm(path: &Path) -> Result<Gray> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_pgm(&bytes).map_err(|msg| Error::Data {
        path: path.into(),
        msg,
    })
}

/// Parses binary PGM bytes.
pub fn parse_pgm(bytes: &[u8]) -> Result<Gray, String> {
    if !bytes.starts_with(b"P5") {
        return Err("not a binary PGM (expected the magic 'P5')".into());
    }
    let mut pos = 2;
    let mut fields = [0usize; 3];
    for f in &mut fields {
        // skip whitespace and comments
        loop {
            match bytes.get(pos) {
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(b'#') => {
                    while bytes.get(pos).is_some_and(|&b| b != b'\n') {
                        pos += 1;
                    }
                }
                _ => break,
            }
        }
        let start = pos;
        while bytes.get(pos).is_some_and(u8::is_ascii_digit) {
            pos += 1;
        }
        let txt = std::str::from_utf8(&bytes[start..pos]).unwrap_or("");
        *f = txt
            .parse()
            .map_err(|_| "malformed PGM header".to_string())?;
    }
    let [width, height, maxval] = fields;
    if maxval != 255 {
        return Err(format!(
            "PGM maxval {maxval} is not supported (8-bit images with maxval 255 only)"
        ));
    }
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(format!("PGM size {width}x{height} is not supported"));
    }
    pos += 1; // the single whitespace after maxval
    let data = bytes
        .get(pos..pos + width * height)
        .ok_or(format!("PGM data is shorter than {width}x{height} bytes"))?;
    Ok(Gray {
        width,
        height,
        pixels: data.to_vec(),
    })
}

/// Writes a binary PGM.
pub fn write_pgm(path: &Path, img: &Gray) -> Result<()> {
    let mut out = format!("P5\n{} {}\n255\n", img.width, img.height).into_bytes();
    out.extend_from_slice(&img.pixels);
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}

/// Reads a PNG and converts it to 8-bit grayscale (RGB by the ITU-R BT.601 luma weights).
pub fn read_png(path: &Path) -> Result<Gray> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let data_err = |msg: String| Error::Data {
        path: path.into(),
        msg,
    };
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder
        .read_info()
        .map_err(|e| data_err(format!("not a readable PNG ({e})")))?;
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(data_err(format!("PNG size {w}x{h} is not supported")));
    }
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| data_err(format!("PNG decoding failed ({e})")))?;
    let channels = frame.color_type.samples();
    let bytes = &buf[..frame.buffer_size()];
    let pixels = bytes
        .chunks_exact(channels)
        .map(|p| match channels {
            1 | 2 => p[0],
            _ => ((299 * p[0] as u32 + 587 * p[1] as u32 + 114 * p[2] as u32 + 500) / 1000) as u8,
        })
        .collect();
    Ok(Gray {
        width: w,
        height: h,
        pixels,
    })
}

/// Writes an RGB PNG (used for flow pictures).
pub fn write_png_rgb(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let err = |e: png::EncodingError| Error::Data {
        path: path.into(),
        msg: e.to_string(),
    };
    let mut w = enc.write_header().map_err(err)?;
    w.write_image_data(rgb).map_err(err)
}

//! Grid figures as one embedded PNG instead of one SVG rectangle per cell
//! (issue 33, item 2): a joystick map of 3,529 cells per panel was a quarter
//! of a megabyte of `<rect>`s; as a PNG of one pixel per cell, scaled up
//! with `image-rendering: pixelated`, it is a few kilobytes and still opens
//! from disk with nothing fetched (a `data:` URI).

use anyhow::{Context as _, Result};
use base64::Engine as _;

/// An RGB image, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Rgb {
    width: u32,
    height: u32,
    /// `3 * width * height` bytes, row by row.
    pixels: Vec<u8>,
}

impl Rgb {
    /// A `width x height` image filled with `fill`.
    pub(crate) fn new(width: u32, height: u32, fill: [u8; 3]) -> Self {
        let n = width as usize * height as usize;
        Rgb {
            width,
            height,
            pixels: fill.repeat(n),
        }
    }

    /// Sets pixel `(x, y)`; a pixel outside the image is ignored (a caller
    /// that rounds a coordinate onto the grid need not check the edges).
    pub(crate) fn set(&mut self, x: u32, y: u32, rgb: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            self.pixels[i..i + 3].copy_from_slice(&rgb);
        }
    }

    /// The image as a PNG file (8-bit RGB, no interlace), encoded by the
    /// `png` crate at its highest compression: the grids are small and flat.
    pub(crate) fn png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::High);
        let mut writer = encoder.write_header().context("writing a PNG header")?;
        writer
            .write_image_data(&self.pixels)
            .context("writing a PNG's pixels")?;
        writer.finish().context("finishing a PNG")?;
        Ok(out)
    }

    /// An SVG `<image>` of the PNG filling `(x, y, w, h)` in the figure's
    /// pixels, one cell per pixel scaled without smoothing.
    pub(crate) fn svg_image(&self, x: i32, y: i32, w: i32, h: i32) -> Result<String> {
        let b64 = base64::engine::general_purpose::STANDARD.encode(self.png()?);
        Ok(format!(
            "<image x=\"{x}\" y=\"{y}\" width=\"{w}\" height=\"{h}\" preserveAspectRatio=\"none\" \
             style=\"image-rendering:pixelated\" href=\"data:image/png;base64,{b64}\"/>\n"
        ))
    }
}

/// `svg` with `extra` inserted before its closing `</svg>` (drawn last, so
/// on top of what plotters drew).
pub(crate) fn insert_before_end(svg: &mut String, extra: &str) {
    match svg.rfind("</svg>") {
        Some(i) => svg.insert_str(i, extra),
        None => svg.push_str(extra),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_png_decodes_to_its_size_and_pixels() {
        let mut img = Rgb::new(3, 2, [255, 255, 255]);
        img.set(0, 0, [1, 2, 3]);
        img.set(2, 1, [9, 8, 7]);
        img.set(5, 5, [0, 0, 0]); // outside: ignored
        let png = img.png().unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(&png[..]))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (3, 2));
        assert_eq!(
            (info.color_type, info.bit_depth),
            (png::ColorType::Rgb, png::BitDepth::Eight)
        );
        assert_eq!(
            &buf[..info.buffer_size()],
            [
                1, 2, 3, 255, 255, 255, 255, 255, 255, //
                255, 255, 255, 255, 255, 255, 9, 8, 7
            ]
        );
    }

    #[test]
    fn the_image_goes_before_the_end_of_the_svg() {
        let mut svg = "<svg><rect/></svg>\n".to_string();
        insert_before_end(&mut svg, "<image/>");
        assert_eq!(svg, "<svg><rect/><image/></svg>\n");
    }
}

//! The backend a figure is drawn on in memory, by its format: SVG text, or a
//! bitmap encoded as PNG. A figure says how it paints ([`Paint`]), once for any
//! backend; [`draw_file`] gives its file's bytes.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::DrawResult;
use super::options::Format;
use crate::error::DrawError;

/// A figure's drawing, on whichever backend its format needs.
pub(super) trait Paint {
    /// Paints the figure on `root` (already filled white).
    fn paint<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

/// The bytes of `figure` drawn at `size` in `format`.
pub(super) fn draw_file(
    format: Format,
    size: (u32, u32),
    figure: &impl Paint,
) -> Result<Vec<u8>, DrawError> {
    match format {
        Format::Svg => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
                root.fill(&WHITE).map_err(DrawError::Svg)?;
                figure.paint(&root).map_err(DrawError::Svg)?;
                root.present().map_err(DrawError::Svg)?;
            }
            Ok(text.into_bytes())
        }
        Format::Png => {
            let mut buf = vec![0u8; size.0 as usize * size.1 as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
                root.fill(&WHITE).map_err(DrawError::Bitmap)?;
                figure.paint(&root).map_err(DrawError::Bitmap)?;
                root.present().map_err(DrawError::Bitmap)?;
            }
            Ok(encode_png(&buf, size)?)
        }
    }
}

fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
        writer.finish()?;
    }
    Ok(out)
}

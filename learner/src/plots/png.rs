//! Every figure also as PNG, rendered from its SVG with resvg (pure Rust: no
//! browser, no system library). The text is set in DejaVu Sans, built into the
//! binary (`learner/assets/`, Bitstream Vera licence beside it), so a PNG is the same
//! on any machine, a container without fonts included.

use std::path::Path;
use std::sync::OnceLock;

use metapolicy_common::files::write_atomically;

use crate::error::{Error, Result};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Pixels per SVG unit: 1.5x, sharp on high-density screens, still small files.
const SCALE: f32 = 1.5;

fn options() -> &'static resvg::usvg::Options<'static> {
    static OPTIONS: OnceLock<resvg::usvg::Options<'static>> = OnceLock::new();
    OPTIONS.get_or_init(|| {
        let mut options = resvg::usvg::Options::default();
        let fonts = options.fontdb_mut();
        fonts.load_font_data(FONT.to_vec());
        // Our SVGs ask for `sans-serif`: that is DejaVu Sans, whatever the host has.
        fonts.set_sans_serif_family("DejaVu Sans");
        options
    })
}

/// `svg` rendered to PNG bytes.
pub fn render(svg: &str) -> Result<Vec<u8>> {
    let invalid = |message: String| Error::invalid("a figure", message);
    let tree = resvg::usvg::Tree::from_str(svg, options())
        .map_err(|e| invalid(format!("its SVG does not parse: {e}")))?;
    let size = tree.size();
    let (w, h) = (
        (size.width() * SCALE).ceil() as u32,
        (size.height() * SCALE).ceil() as u32,
    );
    let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h)
        .ok_or_else(|| invalid(format!("no {w}x{h} canvas for it")))?;
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::from_scale(SCALE, SCALE),
        &mut pixmap.as_mut(),
    );
    encode_rgb(&pixmap).map_err(|e| invalid(format!("encoding its PNG: {e}")))
}

/// The pixmap as an 8-bit RGB PNG (zlib's default level: `Best` took 1.6x the time
/// for 0.3% fewer bytes here). The figures are drawn on white, so alpha is dead
/// weight.
fn encode_rgb(
    pixmap: &resvg::tiny_skia::Pixmap,
) -> std::result::Result<Vec<u8>, png::EncodingError> {
    let rgb: Vec<u8> = pixmap
        .pixels()
        .iter()
        .flat_map(|p| {
            // Premultiplied over white: the colour a viewer would show.
            let c = p.demultiply();
            let a = u16::from(c.alpha());
            let over_white = |v: u8| ((u16::from(v) * a + 255 * (255 - a)) / 255) as u8;
            [
                over_white(c.red()),
                over_white(c.green()),
                over_white(c.blue()),
            ]
        })
        .collect();
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, pixmap.width(), pixmap.height());
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Default);
    encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&rgb)?;
    writer.finish()?;
    Ok(out)
}

/// Writes `svg` to `path` (a `.svg` file) and its PNG beside it.
pub fn write_svg_and_png(path: &Path, svg: &str) -> Result<()> {
    write_atomically(path, svg.as_bytes())?;
    write_atomically(&path.with_extension("png"), &render(svg)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_text_in_the_built_in_font_at_one_and_a_half_times_the_size() {
        let with_text = r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="40" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/><text x="10" y="30" font-size="20">Car-SD 91%</text></svg>"#;
        let blank = r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="40"><rect width="100%" height="100%" fill="white"/></svg>"#;
        let png = render(with_text).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // IHDR: width and height, big-endian, at bytes 16..24.
        let dim = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
        assert_eq!((dim(&png[16..20]), dim(&png[20..24])), (300, 60));
        // The text was drawn: the image is not the blank one's.
        let pixels = |svg: &str| {
            let tree = resvg::usvg::Tree::from_str(svg, options()).unwrap();
            let mut p = resvg::tiny_skia::Pixmap::new(200, 40).unwrap();
            resvg::render(&tree, Default::default(), &mut p.as_mut());
            p.data().iter().filter(|&&b| b < 128).count()
        };
        assert_eq!(pixels(blank), 0);
        assert!(pixels(with_text) > 100, "no text drawn");
    }

    #[test]
    fn bad_svg_is_an_error_not_a_panic() {
        let e = render("<svg").unwrap_err().to_string();
        assert!(e.contains("does not parse"), "{e}");
    }
}

//! What the report tests ask of a page (issue 33): Chromium found by the
//! [`need`](crate::need) rule, a 1440 x 900 screenshot and its check, where an element
//! ends on the page, and that a page fetches nothing.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// Chromium for the test `what` ([`crate::need`]): `$CTELEOP_CHROMIUM`, else `chromium`,
/// `chromium-browser` or `google-chrome` on the `PATH`.
pub fn chromium(what: &str) -> Option<PathBuf> {
    let found = std::env::var_os("CTELEOP_CHROMIUM")
        .map(PathBuf::from)
        .or_else(|| {
            let path = std::env::var_os("PATH")?;
            ["chromium", "chromium-browser", "google-chrome"]
                .iter()
                .flat_map(|n| std::env::split_paths(&path).map(move |d| d.join(n)))
                .find(|p| p.is_file())
        })
        .ok_or_else(|| "chromium not found (apt-get install chromium, or CTELEOP_CHROMIUM)".into());
    crate::need(what, found)
}

/// The arguments every headless run here shares: no sandbox (CI runs as root), no GPU,
/// a 1440 x 900 window, a profile of its own (so two runs never share one).
fn headless(chromium: &Path, profile: &Path) -> Command {
    let mut c = Command::new(chromium);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        "--no-first-run",
        "--window-size=1440,900",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

/// Screenshots `page` (an HTML file) at 1440 x 900 into `png`.
pub fn screenshot(chromium: &Path, page: &Path, png: &Path) -> Result<(), String> {
    let profile = png.with_extension("profile");
    let o = headless(chromium, &profile)
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .map_err(|e| format!("running {}: {e}", chromium.display()))?;
    let _ = std::fs::remove_dir_all(&profile);
    if !png.is_file() {
        return Err(format!(
            "no screenshot: {}",
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    Ok(())
}

/// Runs `script` in a copy of `page` (written beside it, removed afterwards) in headless
/// Chromium and returns what it passes to `done(value)`: the copy has the script appended
/// after `</html>` (the parser puts it at the end of the body), `done` writes the value into
/// the DOM, read back with `--dump-dom`. For what the script can read at once (a layout);
/// the dump does not wait for a paint, so the first paint is read over the DevTools
/// protocol instead (`crates/cteleop/tests/page/mod.rs`).
fn probe(chromium: &Path, page: &Path, script: &str) -> Result<String, String> {
    let html = std::fs::read_to_string(page).map_err(|e| format!("{}: {e}", page.display()))?;
    let probe = format!(
        "<script>(function(){{function done(t){{var p=document.createElement('pre');\
         p.id='cteleop-probe';p.textContent=String(t);document.body.appendChild(p);}}\
         {script}}})();</script>"
    );
    let copy = page.with_file_name(".probe.html");
    std::fs::write(&copy, format!("{html}{probe}")).map_err(|e| e.to_string())?;
    let profile = page.with_file_name(".probe.profile");
    // The DOM is dumped when the page settles; the budget lets an observer's callback
    // run before that without waiting in real time.
    let o = headless(chromium, &profile)
        .args(["--dump-dom", "--virtual-time-budget=3000"])
        .arg(format!("file://{}", copy.display()))
        .output()
        .map_err(|e| format!("running {}: {e}", chromium.display()))?;
    let _ = std::fs::remove_dir_all(&profile);
    let _ = std::fs::remove_file(&copy);
    let dom = String::from_utf8_lossy(&o.stdout);
    let start = "<pre id=\"cteleop-probe\">";
    let at = dom.find(start).ok_or_else(|| {
        format!(
            "the probe wrote nothing into the dumped DOM ({} bytes)",
            dom.len()
        )
    })?;
    let rest = &dom[at + start.len()..];
    let end = rest.find('<').unwrap_or(rest.len());
    Ok(rest[..end].trim().to_string())
}

fn number(what: &str, text: &str) -> Result<f64, String> {
    text.parse::<f64>()
        .map_err(|e| format!("{what} {text:?}: {e}"))
}

/// The bottom edge, in CSS pixels from the top of the page, of the first element of
/// `page` that `selector` picks, laid out in a 1440 x 900 window (e.g. whether it shows
/// on the first screen: at most 900).
pub fn bottom_px(chromium: &Path, page: &Path, selector: &str) -> Result<f64, String> {
    let selector = selector.replace('\\', "\\\\").replace('\'', "\\'");
    let script = format!(
        "var e=document.querySelector('{selector}');\
         done(e?e.getBoundingClientRect().bottom+window.scrollY:'none');"
    );
    number(
        &format!("the bottom of {selector}"),
        &probe(chromium, page, &script)?,
    )
}

/// Runs `f` up to `tries` times, returning the first `Ok` or the last error (a browser
/// that loses its first start to a busy machine is not the page's fault).
pub fn retry<T>(tries: usize, mut f: impl FnMut() -> Result<T, String>) -> Result<T, String> {
    let mut last = Err("no try".to_string());
    for _ in 0..tries.max(1) {
        last = f();
        if last.is_ok() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    last
}

/// Why `html` is not self-contained (a script, stylesheet, image or font it would
/// fetch), if it is not.
pub fn fetches(html: &str) -> Option<&'static str> {
    [
        "<script",
        "<link",
        "src=\"http",
        "href=\"http",
        "url(http",
        "src='http",
        "@import",
    ]
    .into_iter()
    .find(|n| html.contains(n))
}

/// A PNG's size and how many distinct colours its pixels hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PngStats {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Distinct pixel values (a blank screenshot has one).
    pub colors: usize,
}

/// Decodes a PNG (what Chromium writes) with the `png` crate, every pixel normalised to
/// 8 bits per sample, and counts its colours.
pub fn png_stats(png: &[u8]) -> Result<PngStats, String> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(png));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(|e| format!("not a PNG: {e}"))?;
    let size = reader
        .output_buffer_size()
        .ok_or("the image does not fit in memory")?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("decoding: {e}"))?;
    let bpp = info.color_type.samples();
    let colors: std::collections::HashSet<&[u8]> = buf[..info.buffer_size()].chunks(bpp).collect();
    Ok(PngStats {
        width: info.width,
        height: info.height,
        colors: colors.len(),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn encode(width: u32, height: u32, color: png::ColorType, pixels: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, width, height);
        e.set_color(color);
        e.set_depth(png::BitDepth::Eight);
        let mut w = e.write_header().unwrap();
        w.write_image_data(pixels).unwrap();
        w.finish().unwrap();
        out
    }

    #[test]
    fn png_stats_gives_the_size_and_counts_distinct_colours() {
        let rgb = encode(
            2,
            2,
            png::ColorType::Rgb,
            &[0, 0, 0, 9, 9, 9, 0, 0, 0, 0, 0, 0],
        );
        let stats = png_stats(&rgb).unwrap();
        assert_eq!(
            stats,
            PngStats {
                width: 2,
                height: 2,
                colors: 2
            }
        );
        let rgba = encode(
            3,
            1,
            png::ColorType::Rgba,
            &[1, 2, 3, 255, 1, 2, 3, 0, 4, 5, 6, 255],
        );
        assert_eq!(png_stats(&rgba).unwrap().colors, 3);
        assert!(png_stats(b"GIF89a").unwrap_err().contains("not a PNG"));
    }

    #[test]
    fn a_page_that_would_fetch_is_named_and_a_data_uri_is_not() {
        assert_eq!(fetches("<img src=\"http://x/a.png\">"), Some("src=\"http"));
        assert_eq!(fetches("<script>1</script>"), Some("<script"));
        let inline = "<svg><image href=\"data:image/png;base64,AAAA\"/></svg>";
        assert_eq!(fetches(inline), None);
    }

    #[test]
    fn retry_returns_the_first_success_or_the_last_error() {
        let mut n = 0;
        assert_eq!(
            retry(3, || {
                n += 1;
                if n < 2 {
                    Err(format!("try {n}"))
                } else {
                    Ok(n)
                }
            }),
            Ok(2)
        );
        assert_eq!(
            retry(2, || Err::<(), _>("no".to_string())),
            Err("no".into())
        );
    }
}

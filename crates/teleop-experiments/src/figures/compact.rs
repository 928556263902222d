//! Figures as compact SVG (issue 33, item 2): plotters writes one element of
//! about 90 bytes per mark, a `<circle>` per dot and a `<rect>` per bar or
//! band column, and a path's thousand dots or an interval band's thousand
//! columns made most of the report's megabytes. Each run of consecutive marks
//! drawn alike becomes one `<path>`: the dots as zero-length segments with
//! round caps (a dot of the circle's diameter), the rectangles as closed
//! subpaths. The picture is the same (overlapping translucent marks of one
//! run no longer darken where they overlap); the text is untouched.

use std::fmt::Write as _;

/// One mark plotters wrote on a line of its own.
#[derive(Debug, PartialEq)]
enum Mark<'a> {
    /// `<circle cx cy r opacity fill stroke="none" ...>`.
    Dot {
        x: &'a str,
        y: &'a str,
        r: &'a str,
        opacity: &'a str,
        fill: &'a str,
    },
    /// `<rect x y width height opacity fill stroke="none"/>`.
    Rect {
        x: &'a str,
        y: &'a str,
        w: &'a str,
        h: &'a str,
        opacity: &'a str,
        fill: &'a str,
    },
}

impl Mark<'_> {
    /// What marks of one run share.
    fn style(&self) -> (bool, &str, &str, &str) {
        match self {
            Mark::Dot {
                r, opacity, fill, ..
            } => (true, r, opacity, fill),
            Mark::Rect { opacity, fill, .. } => (false, "", opacity, fill),
        }
    }
}

/// The value of attribute `name` in the element `line`.
fn attr<'a>(line: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let at = line.find(&key)? + key.len();
    let len = line[at..].find('"')?;
    Some(&line[at..at + len])
}

fn mark(line: &str) -> Option<Mark<'_>> {
    let line = line.trim();
    if !line.ends_with("/>") || attr(line, "stroke") != Some("none") {
        return None;
    }
    if line.starts_with("<circle ") {
        Some(Mark::Dot {
            x: attr(line, "cx")?,
            y: attr(line, "cy")?,
            r: attr(line, "r")?,
            opacity: attr(line, "opacity")?,
            fill: attr(line, "fill")?,
        })
    } else if line.starts_with("<rect ") {
        Some(Mark::Rect {
            x: attr(line, "x")?,
            y: attr(line, "y")?,
            w: attr(line, "width")?,
            h: attr(line, "height")?,
            opacity: attr(line, "opacity")?,
            fill: attr(line, "fill")?,
        })
    } else {
        None
    }
}

/// One `<path>` drawing every mark of `run` (all of one style).
fn path(run: &[Mark<'_>], out: &mut String) {
    let mut d = String::new();
    for m in run {
        let _ = match m {
            Mark::Dot { x, y, .. } => write!(d, "M{x} {y}h0"),
            Mark::Rect { x, y, w, h, .. } => write!(d, "M{x} {y}h{w}v{h}h-{w}z"),
        };
    }
    let _ = match run[0].style() {
        (true, r, opacity, fill) => {
            let width = r.parse::<f64>().map_or(1.0, |r| 2.0 * r);
            writeln!(
                out,
                "<path d=\"{d}\" fill=\"none\" stroke=\"{fill}\" stroke-opacity=\"{opacity}\" \
                 stroke-width=\"{width}\" stroke-linecap=\"round\"/>"
            )
        }
        (false, _, opacity, fill) => writeln!(
            out,
            "<path d=\"{d}\" fill=\"{fill}\" fill-opacity=\"{opacity}\"/>"
        ),
    };
}

/// A `<polyline>` with each point that repeats the one before it dropped
/// (plotters rounds to whole pixels, so a slow path repeats many), or `None`
/// for any other line.
fn polyline(line: &str) -> Option<String> {
    if !line.trim_start().starts_with("<polyline ") {
        return None;
    }
    let key = " points=\"";
    let at = line.find(key)? + key.len();
    let len = line[at..].find('"')?;
    let mut points = String::with_capacity(len);
    let mut last = None;
    for p in line[at..at + len].split_whitespace() {
        if last != Some(p) {
            points.push_str(p);
            points.push(' ');
            last = Some(p);
        }
    }
    Some(format!("{}{points}{}", &line[..at], &line[at + len..]))
}

/// `svg` with every run of consecutive dots or rectangles of one style as one
/// `<path>`, and repeated points dropped from each polyline; every other line
/// as it was, in its place.
pub(crate) fn compact_svg(svg: &str) -> String {
    let mut out = String::with_capacity(svg.len() / 2);
    let mut run: Vec<Mark<'_>> = Vec::new();
    for line in svg.split_inclusive('\n') {
        match mark(line) {
            Some(m) => {
                if run.last().is_some_and(|last| last.style() != m.style()) {
                    path(&run, &mut out);
                    run.clear();
                }
                run.push(m);
            }
            None => {
                if !run.is_empty() {
                    path(&run, &mut out);
                    run.clear();
                }
                match polyline(line) {
                    Some(p) => out.push_str(&p),
                    None => out.push_str(line),
                }
            }
        }
    }
    if !run.is_empty() {
        path(&run, &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_of_alike_marks_become_one_path_in_place() {
        let svg = "<svg>\n\
            <rect x=\"0\" y=\"0\" width=\"10\" height=\"5\" opacity=\"1\" fill=\"#FFFFFF\" stroke=\"none\"/>\n\
            <rect x=\"1\" y=\"2\" width=\"1\" height=\"3\" opacity=\"0.35\" fill=\"#FF7F0E\" stroke=\"none\"/>\n\
            <rect x=\"2\" y=\"1\" width=\"1\" height=\"4\" opacity=\"0.35\" fill=\"#FF7F0E\" stroke=\"none\"/>\n\
            <text x=\"1\">a &lt; b</text>\n\
            <circle cx=\"3\" cy=\"4\" r=\"2\" opacity=\"1\" fill=\"#1F77B4\" stroke=\"none\" stroke-width=\"1\"/>\n\
            <circle cx=\"5\" cy=\"4\" r=\"2\" opacity=\"1\" fill=\"#1F77B4\" stroke=\"none\" stroke-width=\"1\"/>\n\
            <circle cx=\"6\" cy=\"4\" r=\"2\" opacity=\"1\" fill=\"#1F77B4\" stroke=\"#000000\" stroke-width=\"1\"/>\n\
            </svg>\n";
        assert_eq!(
            compact_svg(svg),
            "<svg>\n\
             <path d=\"M0 0h10v5h-10z\" fill=\"#FFFFFF\" fill-opacity=\"1\"/>\n\
             <path d=\"M1 2h1v3h-1zM2 1h1v4h-1z\" fill=\"#FF7F0E\" fill-opacity=\"0.35\"/>\n\
             <text x=\"1\">a &lt; b</text>\n\
             <path d=\"M3 4h0M5 4h0\" fill=\"none\" stroke=\"#1F77B4\" stroke-opacity=\"1\" stroke-width=\"4\" stroke-linecap=\"round\"/>\n\
             <circle cx=\"6\" cy=\"4\" r=\"2\" opacity=\"1\" fill=\"#1F77B4\" stroke=\"#000000\" stroke-width=\"1\"/>\n\
             </svg>\n"
        );
    }

    #[test]
    fn a_polyline_keeps_one_of_each_run_of_repeated_points() {
        let svg = "<polyline fill=\"none\" points=\"1,2 1,2 1,2 3,4 1,2 1,2 \"/>\n";
        assert_eq!(
            compact_svg(svg),
            "<polyline fill=\"none\" points=\"1,2 3,4 1,2 \"/>\n"
        );
    }

    #[test]
    fn an_svg_without_marks_is_unchanged() {
        let svg = "<svg>\n<polyline points=\"1,2 3,4 \"/>\n<text>x</text>\n</svg>";
        assert_eq!(compact_svg(svg), svg);
    }
}

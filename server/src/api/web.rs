//! The web UI inside the binary: `web/`'s files, included at build time and
//! served at `/` (an installed binary needs no source tree). `--web-dir DIR`
//! serves a folder instead (development: edit, reload).
//!
//! The files are listed by hand: a test checks the list against the
//! folder, so a file added to `web/` without being listed here fails it.

use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};

/// `(path, content type, contents)` of every file the page loads.
pub const FILES: &[(&str, &str, &str)] = &[
    (
        "index.html",
        "text/html; charset=utf-8",
        include_str!("../../../web/index.html"),
    ),
    (
        "style.css",
        "text/css; charset=utf-8",
        include_str!("../../../web/style.css"),
    ),
    ("app.js", JS, include_str!("../../../web/app.js")),
    ("audit.js", JS, include_str!("../../../web/audit.js")),
    (
        "calibration.js",
        JS,
        include_str!("../../../web/calibration.js"),
    ),
    (
        "connection.js",
        JS,
        include_str!("../../../web/connection.js"),
    ),
    ("dom.js", JS, include_str!("../../../web/dom.js")),
    ("faults.js", JS, include_str!("../../../web/faults.js")),
    ("figures.js", JS, include_str!("../../../web/figures.js")),
    ("format.js", JS, include_str!("../../../web/format.js")),
    ("gains.js", JS, include_str!("../../../web/gains.js")),
    (
        "gainscompare.js",
        JS,
        include_str!("../../../web/gainscompare.js"),
    ),
    (
        "gainspanel.js",
        JS,
        include_str!("../../../web/gainspanel.js"),
    ),
    ("goals.js", JS, include_str!("../../../web/goals.js")),
    ("link.js", JS, include_str!("../../../web/link.js")),
    ("live.js", JS, include_str!("../../../web/live.js")),
    ("log.js", JS, include_str!("../../../web/log.js")),
    ("payloads.js", JS, include_str!("../../../web/payloads.js")),
    ("plot.js", JS, include_str!("../../../web/plot.js")),
    ("preview.js", JS, include_str!("../../../web/preview.js")),
    (
        "robotview.js",
        JS,
        include_str!("../../../web/robotview.js"),
    ),
    ("sensors.js", JS, include_str!("../../../web/sensors.js")),
    (
        "serverinfo.js",
        JS,
        include_str!("../../../web/serverinfo.js"),
    ),
    ("status.js", JS, include_str!("../../../web/status.js")),
    (
        "telemetry.js",
        JS,
        include_str!("../../../web/telemetry.js"),
    ),
];

const JS: &str = "text/javascript; charset=utf-8";

/// The file at `uri`'s path (`/` is `index.html`), or 404.
pub async fn serve(uri: Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let path = if path.is_empty() { "index.html" } else { path };
    match FILES.iter().find(|(p, _, _)| *p == path) {
        Some((_, mime, body)) => (
            [
                (header::CONTENT_TYPE, *mime),
                (header::CACHE_CONTROL, "no-cache"),
            ],
            *body,
        )
            .into_response(),
        None => (
            StatusCode::NOT_FOUND,
            [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
            "not found",
        )
            .into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every file of `web/` the page may load is in the binary, and nothing
    /// else is listed.
    #[test]
    fn the_list_is_the_folder() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../web");
        let mut on_disk: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".html") || n.ends_with(".js") || n.ends_with(".css"))
            .collect();
        on_disk.sort();
        let mut listed: Vec<String> = FILES.iter().map(|(p, _, _)| p.to_string()).collect();
        listed.sort();
        assert_eq!(listed, on_disk);
        for (p, _, body) in FILES {
            let disk = std::fs::read_to_string(format!("{dir}/{p}")).unwrap();
            assert_eq!(*body, disk, "{p}");
        }
    }
}

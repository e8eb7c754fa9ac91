//! The web viewer: `GET /` and `GET /ui/{file}`, a single page over the API, its files
//! embedded in the binary (no network, no build step).
//!
//! The page is plain HTML, CSS and JavaScript modules (`ui/`): the API already is the model, so a
//! front-end framework would add a build and a registry without adding a capability. Its
//! responses carry a strict Content-Security-Policy (scripts, styles and connections from
//! this origin only, no inline script), so that nothing a capture holds can run as code.

use axum::extract::Path;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};

use super::AppError;

/// One embedded file: its name under `/ui/`, its media type and its bytes.
struct Asset {
    name: &'static str,
    media_type: &'static str,
    body: &'static str,
}

const INDEX: &str = include_str!("ui/index.html");

const JS: &str = "text/javascript; charset=utf-8";

/// A module of the page, by its name under `ui/`.
macro_rules! module {
    ($name:literal) => {
        Asset {
            name: $name,
            media_type: JS,
            body: include_str!(concat!("ui/", $name)),
        }
    };
}

/// The page's modules (`app.js` imports the others), the error recorder and the styles.
const ASSETS: &[Asset] = &[
    module!("api.js"),
    module!("app.js"),
    module!("capture.js"),
    module!("captures.js"),
    module!("dom.js"),
    module!("errors.js"),
    module!("reconstruct.js"),
    module!("rig.js"),
    module!("views.js"),
    Asset {
        name: "style.css",
        media_type: "text/css; charset=utf-8",
        body: include_str!("ui/style.css"),
    },
];

/// The policy of every viewer response: this origin only; images may also be the page's
/// own canvases (`blob:`, `data:`); no plugins, no framing, no form posts elsewhere.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; \
     style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; \
     base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

fn respond(media_type: &'static str, body: &'static str) -> Response {
    let mut r = body.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(media_type));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CONTENT_SECURITY_POLICY),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    // The files change with the binary: revalidate rather than serve a stale page.
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    r
}

/// `GET /`: the page.
pub(super) async fn index() -> Response {
    respond("text/html; charset=utf-8", INDEX)
}

/// `GET /ui/{file}`: the page's script and stylesheet.
pub(super) async fn asset(Path(name): Path<String>) -> Result<Response, AppError> {
    ASSETS
        .iter()
        .find(|a| a.name == name)
        .map(|a| respond(a.media_type, a.body))
        .ok_or_else(|| {
            AppError::not_found(
                "no_such_file",
                format!(
                    "the viewer has no file {:?}",
                    name.chars().take(64).collect::<String>()
                ),
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn files_are_served_with_their_type_and_policy_and_others_are_404() {
        let page = index().await;
        assert_eq!(
            page.headers()[header::CONTENT_TYPE],
            "text/html; charset=utf-8"
        );
        assert_eq!(
            page.headers()[header::CONTENT_SECURITY_POLICY],
            CONTENT_SECURITY_POLICY
        );
        let js = asset(Path("app.js".into())).await.unwrap();
        assert_eq!(
            js.headers()[header::CONTENT_TYPE],
            "text/javascript; charset=utf-8"
        );
        assert_eq!(js.headers()[header::X_CONTENT_TYPE_OPTIONS], "nosniff");
        for bad in ["../Cargo.toml", "app.js.map", "", "index.html"] {
            let e = asset(Path(bad.into())).await.unwrap_err();
            assert_eq!(e.into_response().status(), 404, "{bad:?}");
        }
    }

    #[test]
    fn the_page_names_only_embedded_files() {
        for src in INDEX.split("/ui/").skip(1) {
            let name = src.split('"').next().unwrap();
            assert!(
                ASSETS.iter().any(|a| a.name == name),
                "index.html loads /ui/{name}, which is not embedded"
            );
        }
        // Every module a module imports is embedded too.
        for a in ASSETS {
            for line in a.body.lines().filter(|l| l.starts_with("import ")) {
                let name = line
                    .split("from './")
                    .nth(1)
                    .and_then(|r| r.split('\'').next())
                    .unwrap_or_else(|| panic!("{}: an import not of ./file.js: {line}", a.name));
                assert!(
                    ASSETS.iter().any(|b| b.name == name),
                    "{} imports ./{name}, which is not embedded",
                    a.name
                );
            }
        }
        // No inline script or handler: the policy would block them.
        assert!(!INDEX.contains("<script>"));
        for handler in [" onclick=", " onload=", " onsubmit=", " onerror="] {
            assert!(
                !INDEX.contains(handler),
                "index.html has an inline {handler}"
            );
        }
    }
}

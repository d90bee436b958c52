//! The page's files: `ServeDir` under the static root, except what resolves outside it.
//!
//! `ServeDir` refuses `..` but follows symlinks, so a link in the static root to
//! `/etc/passwd` (or a directory whose `index.html` is one) would serve that file. Each
//! request's file is resolved first; one whose real path is outside the root's is 404, as
//! a missing file is. (A link swapped between that check and `ServeDir`'s open is not
//! caught: whoever can write the static root can serve anything anyway.)

use std::path::{Path, PathBuf};

use axum::extract::Request;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use percent_encoding::percent_decode_str;
use tower::ServiceExt;
use tower_http::services::ServeDir;

#[derive(Debug, Clone)]
pub struct StaticFiles {
    root: PathBuf,
    files: ServeDir,
}

impl StaticFiles {
    pub fn new(root: &Path) -> StaticFiles {
        StaticFiles {
            root: root.to_path_buf(),
            files: ServeDir::new(root),
        }
    }

    pub async fn serve(self, request: Request) -> Response {
        if self.leaves_root(request.uri().path()).await {
            return StatusCode::NOT_FOUND.into_response();
        }
        match self.files.oneshot(request).await {
            Ok(response) => response.into_response(),
            Err(infallible) => match infallible {},
        }
    }

    /// Whether the file `ServeDir` would open for `path` (itself, or its `index.html` for
    /// a directory) really lies outside the static root.
    async fn leaves_root(&self, path: &str) -> bool {
        let Ok(root) = tokio::fs::canonicalize(&self.root).await else {
            return false;
        };
        let mut file = root.clone();
        for segment in percent_decode_str(path).decode_utf8_lossy().split('/') {
            match segment {
                "" | "." => {}
                // ServeDir refuses the path itself.
                ".." => return false,
                segment => file.push(segment),
            }
        }
        for candidate in [file.join("index.html"), file] {
            let real = tokio::fs::canonicalize(&candidate).await;
            if real.is_ok_and(|real| !real.starts_with(&root)) {
                return true;
            }
        }
        false
    }
}

//! The labelling page over HTTP, one request at a time (a person's clicks, not a load).
//!
//! Routes (every error is plain text naming the frame or file, which the page shows as it is):
//! - `GET /`: the page;
//! - `GET /api/frames`: JSON `{folder, prediction, frames: [{index, name, width, height}]}`,
//!   `prediction` saying what the prediction overlay is (or why there is none);
//! - `GET /api/frames/N/photo`: the photo file as it is;
//! - `GET /api/frames/N/label`: the saved mask, one byte a pixel (255 brick, 0 mortar, 128
//!   ignore), header `X-Label-Version`; 404 when none is saved, 422 with the reason when the file
//!   is not this photo's mask (both with the version a save must name);
//! - `PUT /api/frames/N/label`: saves the body (same bytes) if the file is still at the version in
//!   `X-Label-Base`; 200 with the new version in `X-Label-Version`, 409 when it changed since, 400
//!   for a body of the wrong size or values, 500 when the write failed;
//! - `GET /api/frames/N/prediction`: the current bundle's fused mask (255 brick, 0 mortar), or
//!   404 with why there is none; `X-Prediction-Note` says when the stages sent the frame as
//!   the fail-safe, and why;
//! - `GET /api/frames/N/proposal`: labels proposed from depth (a capture's frames: 255 brick,
//!   0 mortar, 128 unlabelled), or 404 with why there are none.

use std::io::{Cursor, Read};

use tiny_http::{Header, Method, Request, Response};

use super::{LabelError, LabelFolder, Saved, Version};

/// What draws the prediction overlay: the fused mask of the daemon's stages for a frame.
pub trait Predict {
    /// Frame `index`'s prediction in viewable values (255 brick, 0 mortar) with a remark (the
    /// frame was sent as the fail-safe, and why), or why there is none.
    fn predict(&mut self, folder: &LabelFolder, index: usize) -> Result<Prediction, String>;
    /// One line for the page: which bundle, or why there is no overlay.
    fn describe(&self) -> String;
}

/// A frame's prediction.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Prediction {
    pub mask: Vec<u8>,
    /// E.g. why the stages sent the frame as the fail-safe (all brick).
    pub note: Option<String>,
}

/// The folder and its prediction overlay, as the server hands them out.
pub struct LabelState {
    pub folder: LabelFolder,
    pub predictor: Option<Box<dyn Predict>>,
    /// Labels proposed from depth (a capture's frames), 255 brick, 0 mortar, 128 unlabelled.
    pub proposer: Option<Box<dyn Predict>>,
}

type Reply = Response<Cursor<Vec<u8>>>;

fn header(name: &str, value: &str) -> Header {
    Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("ASCII header")
}

fn text(status: u16, body: impl Into<String>) -> Reply {
    Response::from_string(body.into())
        .with_status_code(status)
        .with_header(header("Content-Type", "text/plain; charset=utf-8"))
}

fn bytes(body: Vec<u8>, content_type: &str) -> Reply {
    Response::from_data(body).with_header(header("Content-Type", content_type))
}

fn status_of(err: &LabelError) -> u16 {
    match err {
        LabelError::NoFrame { .. } => 404,
        LabelError::WrongLength { .. } | LabelError::BadValue { .. } => 400,
        LabelError::Conflict { .. } => 409,
        _ => 500,
    }
}

fn json_string(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

/// Serves requests until the server is unblocked or fails.
pub fn serve(server: &tiny_http::Server, state: &mut LabelState) {
    for mut request in server.incoming_requests() {
        let reply = handle(state, &mut request);
        if let Err(err) = request.respond(reply) {
            // The tab went away mid-answer: nothing was lost, the next request is answered.
            tracing::debug!(%err, "label page: reply not delivered");
        }
    }
}

/// The largest request body taken: a frame's mask at 4096 x 4096.
const MAX_BODY: u64 = 4096 * 4096;

fn handle(state: &mut LabelState, request: &mut Request) -> Reply {
    let url = request.url().split('?').next().unwrap_or("").to_string();
    let parts: Vec<&str> = url.trim_matches('/').split('/').collect();
    match (request.method(), parts.as_slice()) {
        (Method::Get, [""]) => bytes(super::PAGE.as_bytes().to_vec(), "text/html; charset=utf-8"),
        (Method::Get, ["api", "frames"]) => frame_list(state),
        (method, ["api", "frames", index, what]) => {
            let Ok(index) = index.parse::<usize>() else {
                return text(404, format!("no frame {index:?}: frames are numbered from 0"));
            };
            match (method, *what) {
                (Method::Get, "photo") => photo(state, index),
                (Method::Get, "label") => label(state, index),
                (Method::Put, "label") => save(state, index, request),
                (Method::Get, "prediction") => overlay(state, index, Overlay::Prediction),
                (Method::Get, "proposal") => overlay(state, index, Overlay::Proposal),
                _ => text(405, format!("{method} {url}: not a route of the labelling page")),
            }
        }
        (method, _) => text(404, format!("{method} {url}: not a route of the labelling page")),
    }
}

fn frame_list(state: &LabelState) -> Reply {
    let frames: Vec<String> = state
        .folder
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            format!(
                "{{\"index\":{i},\"name\":{},\"width\":{},\"height\":{}}}",
                json_string(&f.name),
                f.width,
                f.height
            )
        })
        .collect();
    let prediction = state.predictor.as_ref().map_or_else(
        || "no prediction overlay: brickseg label was started without a bundle".to_string(),
        |p| p.describe(),
    );
    let proposal = state.proposer.as_ref().map_or_else(
        || "no depth proposal: only a capture's frames have the depth it needs".to_string(),
        |p| p.describe(),
    );
    let body = format!(
        "{{\"folder\":{},\"prediction\":{},\"proposal\":{},\"frames\":[{}]}}",
        json_string(&state.folder.dir.display().to_string()),
        json_string(&prediction),
        json_string(&proposal),
        frames.join(",")
    );
    bytes(body.into_bytes(), "application/json")
}

fn photo(state: &LabelState, index: usize) -> Reply {
    let f = match state.folder.frame(index) {
        Ok(f) => f,
        Err(err) => return text(status_of(&err), err.to_string()),
    };
    let lower = f.photo.to_string_lossy().to_ascii_lowercase();
    let kind = if lower.ends_with(".png") { "image/png" } else { "image/jpeg" };
    match std::fs::read(&f.photo) {
        Ok(b) => bytes(b, kind),
        Err(err) => text(500, format!("{}: cannot read {}: {err}", f.name, f.photo.display())),
    }
}

fn label(state: &LabelState, index: usize) -> Reply {
    match state.folder.load(index) {
        Ok((Saved::Mask(m), v)) => {
            bytes(m, "application/octet-stream").with_header(header("X-Label-Version", &v.0))
        }
        Ok((Saved::None, v)) => text(404, "no labels saved yet").with_header(header("X-Label-Version", &v.0)),
        Ok((Saved::Unreadable(why), v)) => text(
            422,
            format!("the saved mask is not usable, so the page starts empty ({why}); saving moves it aside"),
        )
        .with_header(header("X-Label-Version", &v.0)),
        Err(err) => text(status_of(&err), err.to_string()),
    }
}

fn save(state: &LabelState, index: usize, request: &mut Request) -> Reply {
    let base = request
        .headers()
        .iter()
        .find(|h| h.field.equiv("X-Label-Base"))
        .map(|h| Version(h.value.as_str().to_string()));
    let Some(base) = base else {
        return text(400, "a save names the version it started from (header X-Label-Base)");
    };
    let mut body = Vec::new();
    if let Err(err) = request.as_reader().take(MAX_BODY + 1).read_to_end(&mut body) {
        return text(400, format!("the mask was not received whole: {err}"));
    }
    match state.folder.save(index, &body, &base) {
        Ok((v, moved)) => {
            let f = &state.folder.frames[index];
            let mut msg = format!("saved {}", f.mask.display());
            if let Some(aside) = moved {
                msg.push_str(&format!(" (the unusable file before it is now {})", aside.display()));
            }
            tracing::info!(frame = %f.name, version = %v, "labels saved");
            text(200, msg).with_header(header("X-Label-Version", &v.0))
        }
        Err(err) => {
            tracing::warn!(%err, "labels not saved");
            text(status_of(&err), err.to_string())
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Overlay {
    Prediction,
    Proposal,
}

fn overlay(state: &mut LabelState, index: usize, which: Overlay) -> Reply {
    if let Err(err) = state.folder.frame(index) {
        return text(status_of(&err), err.to_string());
    }
    let (source, missing) = match which {
        Overlay::Prediction => {
            (state.predictor.as_mut(), "no prediction overlay: brickseg label was started without a bundle")
        }
        Overlay::Proposal => {
            (state.proposer.as_mut(), "no depth proposal: only a capture's frames have depth")
        }
    };
    let Some(p) = source else {
        return text(404, missing);
    };
    match p.predict(&state.folder, index) {
        Ok(p) => {
            let r = bytes(p.mask, "application/octet-stream");
            // A header carries one line of ASCII.
            match p.note.map(|n| n.replace(|c: char| !c.is_ascii() || c.is_ascii_control(), " ")) {
                Some(n) => r.with_header(header("X-Prediction-Note", &n)),
                None => r,
            }
        }
        Err(why) => text(404, why),
    }
}

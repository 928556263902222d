//! The API described: an OpenAPI 3.1 document generated (utoipa) from the
//! protocol types and the handlers' annotations, served at
//! `/v1/openapi.json` and written to `docs/openapi.json`.
//!
//! A test keeps `docs/openapi.json` equal to [`document`]; CI validates that
//! file with `openapi-spec-validator`.

use std::sync::LazyLock;

use axum::http::StatusCode;
use axum::response::Response;
use utoipa::OpenApi;

use crate::protocol::{
    ClientMessage, DecideRequest, DecisionReply, ErrorReply, FeedbackRequest, OpenRequest,
    PredictorSource, SessionReply, StepReply,
};

#[derive(OpenApi)]
#[openapi(
    info(
        title = "conformal-teleop live server",
        description = "Every user's calibrated sessions: decide (the calibrated interval of the action for a state and an input), then feedback (what the person intended), over HTTP or a WebSocket stream. Non-finite numbers (an unbounded interval's bounds and U, PID's alpha) are sent as null. Every /v1 request carries the access token (`Authorization: Bearer ...`) when the server has one.",
        license(name = "MIT")
    ),
    paths(
        crate::handlers::health,
        crate::handlers::open_session,
        crate::handlers::list_sessions,
        crate::handlers::session_info,
        crate::handlers::session_state,
        crate::handlers::decide,
        crate::handlers::feedback,
        crate::handlers::transitions,
        crate::handlers::queries,
        crate::stream::stream,
        openapi,
    ),
    components(schemas(
        OpenRequest,
        PredictorSource,
        SessionReply,
        ClientMessage,
        DecideRequest,
        FeedbackRequest,
        DecisionReply,
        StepReply,
        ErrorReply,
        teleop_store::query::IntentSource,
        teleop_store::query::QueryAnswer,
        teleop_store::query::QueriesReply,
        teleop_store::query::LoggedQuery,
        teleop_store::query::SourceCounts,
        teleop_session::SessionSettings,
        teleop_session::AdaptSettings,
        teleop_session::AdaptationSummary,
        teleop_session::RefusedRound,
        teleop_session::Decision,
    )),
    tags(
        (name = "sessions", description = "Open, list and export sessions"),
        (name = "control", description = "The control step: decide, then feedback"),
        (name = "server", description = "The server itself"),
    )
)]
struct ApiDoc;

/// The OpenAPI 3.1 document of the server's `/v1` API, as pretty JSON.
pub fn document() -> String {
    let mut text = ApiDoc::openapi()
        .to_pretty_json()
        .unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"));
    text.push('\n');
    text
}

/// This document.
#[utoipa::path(get, path = "/v1/openapi.json", tag = "server",
    responses((status = 200, description = "this OpenAPI 3.1 document", body = Object)))]
pub(crate) async fn openapi() -> Response {
    // Generated once: it depends on nothing but the types.
    static DOCUMENT: LazyLock<String> = LazyLock::new(document);
    crate::api_error::json_response(StatusCode::OK, DOCUMENT.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn docs_openapi_json_is_the_generated_document() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/openapi.json");
        let doc = document();
        let v: serde_json::Value = serde_json::from_str(&doc).unwrap();
        assert_eq!(v["openapi"], "3.1.0");
        for p in [
            "/v1/sessions",
            "/v1/sessions/{id}/decide",
            "/v1/sessions/{id}/feedback",
            "/v1/openapi.json",
        ] {
            assert!(v["paths"][p].is_object(), "{p}");
        }
        assert!(v["components"]["schemas"]["DecideRequest"]["properties"]["lower"].is_object());
        if std::env::var_os("CTELEOP_WRITE_OPENAPI").is_some() {
            std::fs::write(&path, &doc).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == doc,
            "docs/openapi.json is not the generated document: run `CTELEOP_WRITE_OPENAPI=1 cargo test -p teleop-server openapi` and commit it"
        );
    }
}

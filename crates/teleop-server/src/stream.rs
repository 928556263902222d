//! A session's WebSocket stream: rate limited, timed out when idle, every
//! message answered in order.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as UrlPath, State};
use axum::http::StatusCode;
use tokio::sync::OwnedSemaphorePermit;

use crate::api_error::ApiError;
use crate::protocol::ErrorReply;
use crate::sessions::Live;

use crate::app::{App, seq_of};
use crate::handlers::{ApiResult, live_of};

/// The WebSocket stream: `ClientMessage`s in (decide, feedback), `DecisionReply`, `StepReply` or `ErrorReply` out.
#[utoipa::path(get, path = "/v1/sessions/{id}/stream", tag = "control", params(("id" = i64, Path, description = "session id")),
    responses((status = 101, description = "WebSocket upgrade; text messages are `ClientMessage` in, `DecisionReply` / `StepReply` / `ErrorReply` out"),
        (status = 503, description = "too many connections", body = ErrorReply)))]
pub(crate) async fn stream(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
    ws: WebSocketUpgrade,
) -> ApiResult {
    let Ok(permit) = app.websockets.clone().try_acquire_owned() else {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "too_many_connections",
            "the server holds as many WebSocket connections as it accepts",
        ));
    };
    let live = live_of(&app, id).await?;
    let max = app.config.max_message_bytes;
    Ok(ws
        .max_message_size(max)
        .max_frame_size(max)
        .on_upgrade(move |socket| run_stream(socket, app, live, permit)))
}

/// A token bucket: `rate` per second, at most `burst` saved up.
pub(crate) struct Bucket {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
}

impl Bucket {
    fn new(rate: f64, burst: f64) -> Self {
        Self {
            rate,
            burst,
            tokens: burst,
            last: Instant::now(),
        }
    }

    fn take(&mut self) -> bool {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

pub(crate) async fn close(socket: &mut WebSocket, code: u16, reason: &'static str) {
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code,
            reason: reason.into(),
        })))
        .await;
}

/// How long a WebSocket whose idle timer has fired is still given to deliver a
/// message: after the process was paused (a suspended laptop or VM, SIGSTOP)
/// the timer and a message that arrived meanwhile are both ready at once, and
/// the message must win (issue 27, item 9).
pub(crate) const IDLE_GRACE: std::time::Duration = std::time::Duration::from_millis(200);

/// The next message, or `None` once the client has gone or stayed silent for
/// the idle timeout (then it is told so).
pub(crate) async fn next_message(
    socket: &mut WebSocket,
    idle: std::time::Duration,
) -> Option<std::result::Result<Message, axum::Error>> {
    if let Ok(msg) = tokio::time::timeout(idle, socket.recv()).await {
        return msg;
    }
    match tokio::time::timeout(IDLE_GRACE, socket.recv()).await {
        Ok(msg) => msg,
        Err(_) => {
            close(socket, 1001, "idle timeout").await;
            None
        }
    }
}

pub(crate) async fn run_stream(
    mut socket: WebSocket,
    app: Arc<App>,
    live: Arc<Mutex<Live>>,
    _permit: OwnedSemaphorePermit,
) {
    let mut bucket = Bucket::new(app.config.max_messages_per_second, app.config.message_burst);
    let rate_limited = |seq| {
        ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "rate_limited",
            "message rate above the connection's bound; message dropped",
        )
        .seq(seq)
        .json()
    };
    while let Some(msg) = next_message(&mut socket, app.config.idle_timeout).await {
        let reply = match msg {
            Err(_) => {
                // Oversized or broken frame: the connection cannot continue.
                close(&mut socket, 1009, "message rejected").await;
                break;
            }
            Ok(Message::Close(_)) => break,
            // Every data message counts against the rate, whatever its kind.
            Ok(Message::Text(text)) if !bucket.take() => rate_limited(seq_of(text.as_str())),
            Ok(Message::Binary(_)) if !bucket.take() => rate_limited(None),
            Ok(Message::Text(text)) => app.message(&live, text.as_str()),
            Ok(Message::Binary(_)) => ApiError::new(
                StatusCode::BAD_REQUEST,
                "bad_request",
                "binary messages are not supported: send JSON text",
            )
            .json(),
            Ok(_) => continue,
        };
        // A client that does not read is dropped by the connection's send
        // timeout (listener.rs): this send then fails.
        if socket.send(Message::Text(reply.into())).await.is_err() {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bucket_bounds_the_rate() {
        let mut b = Bucket::new(10.0, 5.0);
        let granted = (0..100).filter(|_| b.take()).count();
        assert!((5..=6).contains(&granted), "{granted}");
    }
}

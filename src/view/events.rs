//! `GET /api/events`: a WebSocket that pushes `/api/state`'s JSON whenever
//! it changes, so that the page need not poll.
//!
//! Rules:
//! - On connecting, the client gets the current state; then a new text
//!   message each time the state differs from the one it last got: the
//!   render thread and the edit route tell of each change
//!   ([`Shared::changes`]); a burst of changes may come as one message, the
//!   latest state.
//! - The client has nothing to say: messages from it are read and
//!   dropped, and any over [`MESSAGE_LIMIT`] bytes (a frame or a whole
//!   message) close the socket. Pings get their pong (tungstenite's).
//! - A socket ends, its task with it, when the client closes it or goes
//!   (a read or a write fails), when a push waits more than [`SEND_TIMEOUT`]
//!   (a client that does not read), or when the view stops. Nothing a
//!   client sends makes the server panic.

use super::renderer::Shared;
use super::{AppState, state_json};
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// The largest frame or message accepted from a client, in bytes.
pub const MESSAGE_LIMIT: usize = 4 * 1024;

/// How long one push may wait for the client to take it.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(10);

/// The upgrade to a WebSocket (a request that is not one gets axum's 4xx).
pub async fn events(upgrade: WebSocketUpgrade, State(s): State<AppState>) -> Response {
    upgrade
        .max_message_size(MESSAGE_LIMIT)
        .max_frame_size(MESSAGE_LIMIT)
        .on_upgrade(move |socket| push_states(socket, s.shared, s.event_sockets))
}

/// Counts an open socket for as long as it lives.
struct Open(Arc<AtomicUsize>);

impl Open {
    fn new(count: Arc<AtomicUsize>) -> Open {
        count.fetch_add(1, Ordering::SeqCst);
        Open(count)
    }
}

impl Drop for Open {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The socket's task: the state now, then each changed state, until the
/// socket ends (see the module's rules).
async fn push_states(mut socket: WebSocket, shared: Arc<Shared>, open: Arc<AtomicUsize>) {
    let _open = Open::new(open);
    let mut changes = shared.changes();
    let mut last_sent = String::new();
    loop {
        // Marked seen before the state is read: a change after the read wakes the wait below.
        changes.borrow_and_update();
        if shared.stopped() {
            let _ = socket.send(Message::Close(None)).await;
            return;
        }
        let state = state_json(&shared).to_string();
        if state != last_sent {
            let sent = tokio::time::timeout(SEND_TIMEOUT, socket.send(state.clone().into())).await;
            if !matches!(sent, Ok(Ok(()))) {
                return;
            }
            last_sent = state;
        }
        tokio::select! {
            changed = changes.changed() => {
                if changed.is_err() {
                    return; // the view is gone
                }
            }
            message = socket.recv() => match message {
                Some(Ok(Message::Close(_))) => {
                    // Sends the reply to the client's close (queued by tungstenite).
                    let _ = tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Close(None))).await;
                    return;
                }
                Some(Err(_)) | None => return,
                Some(Ok(_)) => {} // nothing to answer
            },
        }
    }
}

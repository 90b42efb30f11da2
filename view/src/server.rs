//! The web server: the page's three files and its socket.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{Message as WsMessage, WebSocket, WebSocketUpgrade};
use axum::extract::{RawQuery, State};
use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;
use tokio::time::{Instant, MissedTickBehavior};

use crate::feed::{Cursor, End, Feed, FRAME_INTERVAL};
use crate::picture::Message;
use crate::recording::{Player, Recording, Request};

/// What a view shows.
#[derive(Debug, Clone)]
pub enum Source {
    /// A run as it goes.
    Feed(Arc<Feed>),
    /// A recording.
    Recording(Arc<Recording>),
}

/// A view that cannot start.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// The view's thread cannot start.
    #[error("cannot start the view's thread: {0}")]
    Thread(std::io::Error),
    /// The address is taken or not this host's.
    #[error("cannot serve the view on {address}: {reason}")]
    Bind {
        /// The address asked for.
        address: SocketAddr,
        /// Why.
        reason: std::io::Error,
    },
}

/// The view's port, taken.
#[derive(Debug)]
pub struct Bound {
    listener: std::net::TcpListener,
    /// The page's address, `http://IP:PORT/`.
    pub url: String,
}

/// Takes `address` (port 0: a free one) for the view before anything
/// starts, so that a taken port fails first.
pub fn bind(address: SocketAddr) -> Result<Bound, ViewError> {
    let bound = || {
        let listener = std::net::TcpListener::bind(address)?;
        listener.set_nonblocking(true)?;
        let url = format!("http://{}/", listener.local_addr()?);
        Ok(Bound { listener, url })
    };
    bound().map_err(|reason| ViewError::Bind { address, reason })
}

/// The view's server, on a thread of its own with a one-thread runtime:
/// the pages' work (JSON, sockets) never runs on the run's runtime, whose
/// threads step the vehicles in `tasks`. It serves until the process ends.
#[derive(Debug)]
pub struct Server {
    failed: tokio::sync::oneshot::Receiver<std::io::Error>,
}

impl Server {
    /// Starts serving the page for `source` on `bound`.
    pub fn spawn(bound: Bound, source: Source) -> Result<Server, ViewError> {
        let (fail, failed) = tokio::sync::oneshot::channel();
        std::thread::Builder::new()
            .name("view".into())
            .spawn(move || {
                let served = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .and_then(|runtime| runtime.block_on(serve(bound, source)));
                if let Err(e) = served {
                    let _ = fail.send(e);
                }
            })
            .map_err(ViewError::Thread)?;
        Ok(Server { failed })
    }

    /// Resolves if the server fails (it never ends otherwise).
    pub async fn failed(self) -> std::io::Error {
        match self.failed.await {
            Ok(e) => e,
            Err(_) => std::future::pending().await,
        }
    }
}

/// Serves the page for `source` on `bound` (inside a runtime) until the
/// task is dropped, the pages' sockets with it: a page keeps what it was
/// sent.
pub async fn serve(bound: Bound, source: Source) -> std::io::Result<()> {
    let listener = tokio::net::TcpListener::from_std(bound.listener)?;
    let page = Router::new()
        .route(
            "/",
            get(|| async { asset("text/html", "index.html", INDEX) }),
        )
        .route(
            "/view.js",
            get(|| async { asset("text/javascript", "view.js", SCRIPT) }),
        )
        .route(
            "/view.css",
            get(|| async { asset("text/css", "view.css", STYLE) }),
        )
        .route("/ws", get(socket))
        .with_state(source);
    axum::serve(listener, page).await
}

const INDEX: &str = include_str!("../assets/index.html");
const SCRIPT: &str = include_str!("../assets/view.js");
const STYLE: &str = include_str!("../assets/view.css");

/// One of the page's files: the one compiled in, or, for work on the page
/// without a rebuild, the file of that name in `PLATOON_VIEW_ASSETS`.
fn asset(kind: &'static str, name: &str, compiled: &'static str) -> impl IntoResponse {
    let body = match std::env::var_os("PLATOON_VIEW_ASSETS") {
        Some(dir) => std::fs::read_to_string(std::path::Path::new(&dir).join(name))
            .unwrap_or_else(|e| format!("PLATOON_VIEW_ASSETS: {name}: {e}")),
        None => compiled.to_string(),
    };
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
}

async fn socket(
    upgrade: WebSocketUpgrade,
    State(source): State<Source>,
    RawQuery(query): RawQuery,
) -> impl IntoResponse {
    let interval = page_interval(query.as_deref());
    upgrade.on_upgrade(move |socket| async move {
        let gone = match source {
            Source::Feed(feed) => follow(socket, feed, interval).await,
            Source::Recording(recording) => play(socket, recording, interval).await,
        };
        tracing::debug!("a page left the view: {gone}");
    })
}

/// How often a page is sent news: the socket's `?fps=N` (1-30, what the
/// page draws) asks for at most N frames a second, so a page that draws 10
/// is not sent 30 to parse; without it, or with a value that is not a
/// number, [`FRAME_INTERVAL`].
fn page_interval(query: Option<&str>) -> Duration {
    let fps = query
        .into_iter()
        .flat_map(|query| query.split('&'))
        .find_map(|pair| pair.strip_prefix("fps=")?.parse::<f64>().ok())
        .filter(|fps| fps.is_finite());
    match fps {
        Some(fps) => Duration::from_secs_f64(1.0 / fps.clamp(1.0, 30.0)).max(FRAME_INTERVAL),
        None => FRAME_INTERVAL,
    }
}

/// Why a socket ended.
type Gone = &'static str;

async fn send(socket: &mut WebSocket, text: String) -> Result<(), Gone> {
    socket
        .send(WsMessage::Text(text.into()))
        .await
        .map_err(|_| "the page went away")
}

/// Whether a page's message closes the socket; other messages are ignored
/// on a feed.
fn closes(incoming: &Option<Result<WsMessage, axum::Error>>) -> bool {
    matches!(
        incoming,
        None | Some(Err(_)) | Some(Ok(WsMessage::Close(_)))
    )
}

/// A page watching a run: the run, then at most one batch of news per
/// `interval`. A slow page only falls behind: it is sent the latest frame
/// when it is ready, never the ones it missed. The page counts as ready
/// (for a run held until one is) once it says so, `{"ready": true}`; it
/// asks for nothing else of a run.
async fn follow(mut socket: WebSocket, feed: Arc<Feed>, interval: Duration) -> Gone {
    let mut ready = None;
    let mut news = feed.subscribe();
    let mut cursor = Cursor::default();
    let result: Result<(), Gone> = async {
        send(&mut socket, feed.run_message()).await?;
        loop {
            let unsent = feed.unsent(&mut cursor);
            if !unsent.columns.is_empty() {
                let columns = Message::Columns {
                    columns: unsent.columns.iter().map(|column| &**column).collect(),
                };
                send(&mut socket, columns.to_text()).await?;
            }
            if let Some(frame) = &unsent.frame {
                send(&mut socket, Message::Frame(frame).to_text()).await?;
            }
            if let Some(end) = &unsent.end {
                let (how, message) = match end {
                    End::Stopped => ("stopped", None),
                    End::Failed(why) => ("failed", Some(why.as_str())),
                };
                send(&mut socket, Message::End { how, message }.to_text()).await?;
            }
            let next = Instant::now() + interval;
            tokio::select! {
                changed = news.changed() => if changed.is_err() {
                    return Err("the run's feed closed");
                },
                incoming = socket.recv() => match incoming {
                    Some(Ok(WsMessage::Text(text)))
                        if Request::parse(&text) == Ok(Request::Ready(true)) =>
                    {
                        ready.get_or_insert_with(|| feed.page_ready());
                    }
                    incoming if closes(&incoming) => return Err("the page closed"),
                    _ => {}
                },
            }
            // Paced, but the end goes out at once: the launcher says the
            // page shows it. What comes meanwhile is sent at the top.
            let ended = async {
                while !feed.is_over() {
                    if news.changed().await.is_err() {
                        return;
                    }
                }
            };
            tokio::select! {
                _ = tokio::time::sleep_until(next) => {}
                _ = ended => {}
            }
        }
    }
    .await;
    result.err().unwrap_or("done")
}

/// A page playing a recording: the run and its whole history, then the
/// frame on screen whenever it changes, at most once per `interval`.
async fn play(mut socket: WebSocket, recording: Arc<Recording>, interval: Duration) -> Gone {
    let mut player = Player::new(&recording);
    let result: Result<(), Gone> = async {
        for text in recording.opening() {
            send(&mut socket, text).await?;
        }
        let mut ticks = tokio::time::interval(interval);
        ticks.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let mut last = Instant::now();
        let mut shown_step = None;
        let mut shown_playback = None;
        loop {
            if shown_step != Some(player.step()) {
                shown_step = Some(player.step());
                let frame = recording.frame(player.step());
                send(&mut socket, Message::Frame(&frame).to_text()).await?;
            }
            if shown_playback != Some((player.playing, player.speed.to_bits())) {
                shown_playback = Some((player.playing, player.speed.to_bits()));
                let playback = Message::Playback {
                    playing: player.playing,
                    speed: player.speed,
                };
                send(&mut socket, playback.to_text()).await?;
            }
            tokio::select! {
                at = ticks.tick() => {
                    player.advance(at.duration_since(last).as_secs_f64());
                    last = at;
                }
                incoming = socket.recv() => match incoming {
                    Some(Ok(WsMessage::Text(text))) => match Request::parse(&text) {
                        Ok(request) => player.obey(request),
                        Err(why) => {
                            let refused = Message::Refused { message: &why };
                            send(&mut socket, refused.to_text()).await?;
                        }
                    },
                    incoming if closes(&incoming) => return Err("the page closed"),
                    _ => {}
                },
            }
        }
    }
    .await;
    result.err().unwrap_or("done")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_asks_for_its_frame_rate_within_1_to_30() {
        let ms = |query| page_interval(query).as_secs_f64() * 1000.0;
        assert_eq!(ms(Some("fps=10")), 100.0);
        assert_eq!(ms(Some("x=1&fps=4")), 250.0);
        assert_eq!(ms(Some("fps=0.5")), 1000.0);
        let thirtieth = Duration::from_secs_f64(1.0 / 30.0);
        assert_eq!(page_interval(Some("fps=30")), thirtieth);
        assert_eq!(page_interval(Some("fps=1000")), thirtieth);
        // No rate: the display rate.
        assert_eq!(page_interval(Some("fps=ten")), FRAME_INTERVAL);
        assert_eq!(page_interval(Some("fps=NaN")), FRAME_INTERVAL);
        assert_eq!(page_interval(None), FRAME_INTERVAL);
    }
}

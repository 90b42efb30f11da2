//! The browser page of a run or a recording, as `launch --view` and `view`
//! serve it: where it is served, and how long it stays up after a run.

use std::net::SocketAddr;

use platoon_nodes::Ended;
use platoon_view::feed::{End, Feed};
use platoon_view::{Bound, Server, Source};

/// The default address of the view: a free port on the loopback interface.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:0";

/// Takes the view's address before anything else starts (exit 2 when
/// taken).
pub fn bind(flag: &str, address: SocketAddr) -> anyhow::Result<Bound> {
    platoon_view::bind(address).map_err(|e| crate::bad_input(format!("{flag} {address}: {e}")))
}

/// Serves the page on its own thread and says where it is, once it can be
/// opened.
pub fn serve(bound: Bound, source: Source) -> anyhow::Result<Server> {
    let url = bound.url.clone();
    let server = Server::spawn(bound, source)?;
    eprintln!("view: {url}");
    Ok(server)
}

/// Tells the pages how the run ended.
pub fn end_feed(feed: &Feed, ended: &Ended) {
    feed.end(match ended {
        Ended::Stopped => End::Stopped,
        Ended::Aborted(why) => End::Failed(why.clone()),
    });
}

/// Keeps the page up until a signal, which then only ends the view (the
/// command exits as it would have), or until the server fails.
pub async fn linger(server: Server, what: &str) -> anyhow::Result<()> {
    eprintln!("view: {what}; Ctrl-C to quit");
    tokio::select! {
        e = server.failed() => Err(anyhow::anyhow!("the view's server failed: {e}")),
        _ = crate::signals::stopped() => {
            crate::signals::forget();
            Ok(())
        }
    }
}

/// After a run the page showed has ended (and [`end_feed`] told it how):
/// the page stays up (`what` says why) until a signal, which then ends only
/// the page. A signal that came already ended only the page after a
/// complete run (the command exits as the run did); after a run it stopped,
/// there is no page to keep.
pub async fn after_run(server: Server, ended: &Ended, what: &str) -> anyhow::Result<()> {
    match (crate::signals::caught(), ended) {
        (None, _) => linger(server, what).await,
        (Some(_), Ended::Stopped) => {
            crate::signals::forget();
            Ok(())
        }
        (Some(_), Ended::Aborted(_)) => Ok(()),
    }
}

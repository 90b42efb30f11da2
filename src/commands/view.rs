//! `platoon view`: the page of a recording, or of a run elsewhere watched
//! on the bus; and the view's pieces that `launch --view` shares.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use platoon_messages::topics;
use platoon_nodes::observer;
use platoon_nodes::Ended;
use platoon_view::feed::{End, Feed};
use platoon_view::picture::Origin;
use platoon_view::recording::Recording;
use platoon_view::{Bound, Server, Source};

use super::bus::BusArgs;

#[derive(clap::Args)]
pub struct Args {
    /// `REC.mcap [ADDR]`: the recording to play, and where to serve the
    /// page; with --run, only `[ADDR]` [default ADDR: a free port on
    /// 127.0.0.1].
    #[arg(value_name = "REC.mcap|ADDR", num_args = 0..=2)]
    places: Vec<String>,
    /// Watch this run on the bus (with --connect ENDPOINT), as an outside
    /// observer: the run's <run> id.
    #[arg(long)]
    run: Option<String>,
    /// The observer's name in its liveliness token `alive/observer/<name>`
    /// (a launcher started with --observers 1 waits for it).
    #[arg(long, default_value = "view", requires = "run")]
    name: String,
    /// With --run: join the run (declare the observer's token) only once a
    /// page is open and has drawn, so a launcher waiting for an observer
    /// waits for it.
    #[arg(long, requires = "run")]
    wait: bool,
    /// Zenoh mode with --run [default: client].
    #[arg(long, value_parser = ["peer", "client"], requires = "run")]
    mode: Option<String>,
    /// Seconds to wait for the run's clock to serve the run.
    #[arg(long, default_value_t = 60.0)]
    patience: f64,
    #[command(flatten)]
    bus: BusArgs,
}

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

fn address(text: Option<&String>) -> anyhow::Result<SocketAddr> {
    let text = text.map_or(DEFAULT_ADDRESS, String::as_str);
    text.parse().map_err(|_| {
        crate::bad_input(format!(
            "view address `{text}` is invalid: expected IP:PORT, e.g. 127.0.0.1:8080"
        ))
    })
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let (recording, address) = match (&args.run, args.places.as_slice()) {
        (Some(_), [address]) if !address.ends_with(".mcap") => {
            (None, self::address(Some(address))?)
        }
        (Some(_), []) => (None, self::address(None)?),
        (Some(_), _) => return Err(crate::bad_input(
            "platoon view --run ID takes only the page's [ADDR]: a recording or --run, not both",
        )),
        (None, [recording, rest @ ..]) => {
            (Some(PathBuf::from(recording)), self::address(rest.first())?)
        }
        (None, []) => {
            return Err(crate::bad_input(
                "platoon view needs a recording (platoon view REC.mcap) or a run on the bus \
                 (platoon view --connect ENDPOINT --run ID)",
            ))
        }
    };
    if !topics::is_valid_run_id(&args.name) {
        return Err(crate::bad_input(format!(
            "--name `{}` is invalid: expected letters, digits, '-', '_' or '.'",
            args.name
        )));
    }
    let bound = bind("view", address)?;
    let recording = recording
        .map(|path| Recording::open(&path).map(Arc::new))
        .transpose()?;
    if let Some(recording) = &recording {
        if let Some(why) = &recording.truncated {
            eprintln!(
                "warning: {why}: the view shows the {} complete steps",
                recording.steps
            );
        }
    }
    crate::signals::install()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        match recording {
            Some(recording) => {
                let server = serve(bound, Source::Recording(recording))?;
                linger(server, "the page plays the recording").await
            }
            None => watch(&args, bound).await,
        }
    })
}

/// Watches a run on the bus, then keeps its page up.
async fn watch(args: &Args, bound: Bound) -> anyhow::Result<()> {
    let run = args.run.as_deref().expect("--run in bus mode");
    let (session, spec) =
        super::node::join(run, args.mode.clone(), args.patience, &args.bus, false).await?;
    let (feed, mut sampler) = Feed::new(&spec, Origin::Bus);
    let server = serve(bound, Source::Feed(feed.clone()))?;
    if args.wait {
        eprintln!("view: waiting for a page to open and draw");
        tokio::select! {
            () = feed.first_ready_page() => {}
            _ = crate::signals::stopped() => return Ok(()),
        }
    }
    eprintln!(
        "view: watching run {run} ({} vehicles)",
        spec.roster.ring.vehicles
    );
    let watched = tokio::select! {
        watched = observer::watch(&session, &spec, &args.name, |done| {
            sampler.step(done.step, done.states, done.metrics)
        }) => watched,
        why = crate::signals::stopped() => Ok(Ended::Aborted(format!("interrupted by {why}"))),
    };
    let _ = session.close().await;
    let ended = watched?;
    end_feed(&feed, &ended);
    let result = match ended {
        Ended::Stopped => {
            eprintln!("view: run {run} is complete");
            Ok(())
        }
        Ended::Aborted(why) => {
            eprintln!("view: run {run} ended early: {why}");
            Err(anyhow::anyhow!("run {run} ended early: {why}"))
        }
    };
    match crate::signals::caught() {
        None => linger(server, "the page shows the run's end").await?,
        // A signal between the run's end and the lingering page ends only
        // the page (a run it had stopped would have ended early).
        Some(_) if result.is_ok() => crate::signals::forget(),
        Some(_) => {}
    }
    // As the launcher's: the exit code is the run's.
    result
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

//! `platoon view`: the page of a recording, or of a run elsewhere watched
//! on the bus.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use platoon_messages::topics;
use platoon_nodes::observer;
use platoon_nodes::Ended;
use platoon_view::feed::Feed;
use platoon_view::picture::Origin;
use platoon_view::recording::Recording;
use platoon_view::{Bound, Source};
use zenoh::config::WhatAmI;

use super::bus::BusArgs;
use super::page;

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
    #[arg(long, value_parser = super::bus::modes(&["peer", "client"]), requires = "run")]
    mode: Option<WhatAmI>,
    /// Seconds to wait for the run's clock to serve the run.
    #[arg(long, default_value_t = 60.0)]
    patience: f64,
    #[command(flatten)]
    bus: BusArgs,
}

fn address(text: Option<&String>) -> anyhow::Result<SocketAddr> {
    let text = text.map_or(page::DEFAULT_ADDRESS, String::as_str);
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
    let bound = page::bind("view", address)?;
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
                let server = page::serve(bound, Source::Recording(recording))?;
                page::linger(server, "the page plays the recording").await
            }
            None => watch(&args, bound).await,
        }
    })
}

/// Watches a run on the bus, then keeps its page up.
async fn watch(args: &Args, bound: Bound) -> anyhow::Result<()> {
    let run = args.run.as_deref().expect("--run in bus mode");
    let (session, spec) = super::bus::join(run, args.mode, args.patience, &args.bus, false).await?;
    let (feed, mut sampler) = Feed::new(&spec, Origin::Bus);
    let server = page::serve(bound, Source::Feed(feed.clone()))?;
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
    page::end_feed(&feed, &ended);
    let result = match &ended {
        Ended::Stopped => {
            eprintln!("view: run {run} is complete");
            Ok(())
        }
        Ended::Aborted(why) => {
            eprintln!("view: run {run} ended early: {why}");
            Err(anyhow::anyhow!("run {run} ended early: {why}"))
        }
    };
    page::after_run(server, &ended, "the page shows the run's end").await?;
    // As the launcher's: the exit code is the run's.
    result
}

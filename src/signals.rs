//! SIGINT, SIGTERM and SIGHUP end a long-running command cleanly: the
//! command hears the first one (a future for the async commands, a flag for
//! the loops), closes its recording, tells its children to stop, reaps
//! them, and exits with 128 + the signal's number (130, 143, 129). Batch
//! systems, `timeout`, systemd and container runtimes send SIGTERM; a
//! terminal sends SIGINT; a closed terminal SIGHUP. A second signal, more
//! than a second after the first, ends the program at once, for a user who
//! does not want to wait (a copy within the second, as `timeout` and
//! terminals send to a process and its group, is the same request).

use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::OnceLock;

use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::watch;

/// The signal that ended the command, once one has come (0 before).
static CAUGHT: AtomicI32 = AtomicI32::new(0);

/// Tells the async waiters.
static NEWS: OnceLock<watch::Sender<i32>> = OnceLock::new();

/// The three signals, by number and name.
const SIGNALS: [(i32, &str); 3] = [(2, "SIGINT"), (15, "SIGTERM"), (1, "SIGHUP")];

/// Starts listening (once; later calls do nothing). From here on the
/// signals no longer kill the process at once: the command must look at
/// [`caught`] or await [`stopped`].
pub fn install() -> anyhow::Result<()> {
    if NEWS.get().is_some() {
        return Ok(());
    }
    let (news, _) = watch::channel(0);
    let _ = NEWS.set(news);
    let (ready_in, ready) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .expect("a runtime for signals");
            runtime.block_on(listen(ready_in));
        })?;
    // Handlers are in place before the command goes on.
    ready.recv()??;
    Ok(())
}

async fn listen(ready: std::sync::mpsc::Sender<anyhow::Result<()>>) {
    let streams = (|| {
        Ok::<_, std::io::Error>((
            signal(SignalKind::interrupt())?,
            signal(SignalKind::terminate())?,
            signal(SignalKind::hangup())?,
        ))
    })();
    let (mut interrupt, mut terminate, mut hangup) = match streams {
        Ok(streams) => streams,
        Err(e) => {
            let _ = ready.send(Err(e.into()));
            return;
        }
    };
    let _ = ready.send(Ok(()));
    let mut first: Option<(std::time::Instant, i32)> = None;
    loop {
        let number = tokio::select! {
            Some(()) = interrupt.recv() => 2,
            Some(()) = terminate.recv() => 15,
            Some(()) = hangup.recv() => 1,
            else => return,
        };
        if let Some((at, first)) = first {
            // `timeout` and terminals signal the process and its group: a
            // copy within a moment is the same request.
            if at.elapsed() > std::time::Duration::from_secs(1) {
                eprintln!("{}: stopping at once", name(number));
                std::process::exit(128 + first);
            }
            continue;
        }
        first = Some((std::time::Instant::now(), number));
        CAUGHT.store(number, Ordering::SeqCst);
        eprintln!("{}: stopping cleanly (again to stop at once)", name(number));
        if let Some(news) = NEWS.get() {
            news.send_replace(number);
        }
    }
}

fn name(number: i32) -> &'static str {
    SIGNALS
        .iter()
        .find(|(n, _)| *n == number)
        .map_or("a signal", |(_, name)| name)
}

/// The name of the signal that stopped the command, if one did.
pub fn caught() -> Option<&'static str> {
    match CAUGHT.load(Ordering::SeqCst) {
        0 => None,
        number => Some(name(number)),
    }
}

/// The exit code of a command a signal stopped: 128 + its number.
pub fn exit_code() -> Option<u8> {
    match CAUGHT.load(Ordering::SeqCst) {
        0 => None,
        number => u8::try_from(128 + number).ok(),
    }
}

/// Forgets the signal that came: it ended only what was left to do (a
/// view kept up after its run), so the command exits as it would have.
pub fn forget() {
    CAUGHT.store(0, Ordering::SeqCst);
}

/// Resolves with the signal's name once one has come ([`install`] first).
pub async fn stopped() -> String {
    let Some(news) = NEWS.get() else {
        return std::future::pending().await;
    };
    let mut news = news.subscribe();
    let number = match news.wait_for(|&number| number != 0).await {
        Ok(number) => *number,
        // The sender lives in a static: it never closes.
        Err(_) => return std::future::pending().await,
    };
    name(number).to_string()
}

//! The run's spec on the bus: the clock serves it on `platoon/<run>/roster`,
//! any node fetches it by run id.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use platoon_messages::{codec, topics};
use platoon_model::run::RunSpec;
use zenoh::Session;

use crate::bus::zerr;

/// Answers every query on the roster key with the encoded spec, for as long
/// as the returned queryable lives.
pub async fn serve(
    session: &Session,
    spec: &RunSpec,
) -> anyhow::Result<zenoh::query::Queryable<()>> {
    let payload = codec::encode(spec);
    let key = topics::roster(&spec.run);
    session
        .declare_queryable(key.clone())
        .callback(move |query| {
            use zenoh::Wait;
            if let Err(e) = query.reply(key.clone(), payload.clone()).wait() {
                tracing::warn!("cannot answer a roster query: {e}");
            }
        })
        .await
        .map_err(zerr)
}

/// Fetches the spec of `run`, asking again until it is served or `patience` ends.
pub async fn fetch(session: &Session, run: &str, patience: Duration) -> anyhow::Result<RunSpec> {
    let started = Instant::now();
    let key = topics::roster(run);
    loop {
        let replies = session
            .get(key.clone())
            .timeout(Duration::from_millis(500))
            .await
            .map_err(zerr)?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                let spec: RunSpec = codec::decode(&sample.payload().to_bytes())
                    .with_context(|| format!("the roster of run {run} on {key}"))?;
                return Ok(spec);
            }
        }
        if started.elapsed() > patience {
            bail!("no clock serves run {run} (nothing answered on {key} for {patience:?})");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

//! What the commands print: summaries as a table or JSON, rates, warnings.

use std::io::Write;
use std::time::Duration;

/// `println!` for the commands' output. A closed pipe (`platoon info REC |
/// head`) ends the program quietly with exit code 0, as ripgrep does, instead
/// of a panic; nothing is left to close by then, since every command prints
/// its results after its files are written.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::output::line(format_args!($($arg)*))
    };
}

/// Writes one line to stdout (see [`outln!`]).
pub fn line(args: std::fmt::Arguments) {
    let mut out = std::io::stdout().lock();
    let written = out
        .write_fmt(args)
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush());
    match written {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => {
            eprintln!("error: cannot write to standard output: {e}");
            std::process::exit(1);
        }
    }
}

use platoon_model::engine::Summary;

/// Prints a run's summary: a readable table, or one JSON object.
pub fn summary(summary: &Summary, json: bool) -> anyhow::Result<()> {
    let f = &summary.figures;
    if f.fuel_g_per_km.is_none() {
        eprintln!(
            "warning: mean speed {} m/s is below 1e-6 m/s: per-km fuel and emissions are undefined (null)",
            f.mean_speed
        );
    }
    if json {
        outln!("{}", serde_json::to_string(summary)?);
        return Ok(());
    }
    let per_km = |x: Option<f64>, digits: usize| match x {
        Some(x) => format!("{x:.digits$} g/km"),
        None => "undefined (standing traffic)".into(),
    };
    let r = &summary.roles;
    outln!("scenario     {}", summary.name);
    outln!(
        "strategy     {}  (topology {})",
        summary.strategy,
        summary.topology
    );
    outln!(
        "vehicles     {}  (CAVs {}: HV {}, LV1 {}, LV2 {}, PV {})",
        summary.vehicles,
        summary.cavs,
        r.hv,
        r.lv1,
        r.lv2,
        r.pv
    );
    if !summary.external.is_empty() {
        let ids: Vec<String> = summary.external.iter().map(u32::to_string).collect();
        outln!(
            "external     {}  (commands from controllers outside)",
            ids.join(", ")
        );
    }
    outln!(
        "simulated    {} s in {} steps",
        summary.duration,
        summary.steps
    );
    outln!("mean speed   {:.3} m/s", f.mean_speed);
    outln!("fuel         {}", per_km(f.fuel_g_per_km, 2));
    outln!("CO2          {}", per_km(f.co2_g_per_km, 2));
    outln!("NOx          {}", per_km(f.nox_g_per_km, 5));
    outln!("VOC          {}", per_km(f.voc_g_per_km, 5));
    outln!("PM           {}", per_km(f.pm_g_per_km, 6));
    outln!("collisions   {}", f.collisions);
    outln!("min gap      {:.3} m", f.min_gap);
    Ok(())
}

/// Reports how fast a run went, on stderr.
pub fn rate(steps: u64, simulated: f64, vehicles: u32, elapsed: Duration) {
    let seconds = elapsed.as_secs_f64().max(1e-9);
    let vehicle_steps = steps as f64 * vehicles as f64 / seconds;
    // Millions when the inline engine set the pace, thousands when the bus did.
    let vehicle_steps = if vehicle_steps >= 1e6 {
        format!("{:.1} M", vehicle_steps / 1e6)
    } else {
        format!("{:.0} k", vehicle_steps / 1e3)
    };
    eprintln!(
        "{steps} steps ({simulated} s simulated) in {seconds:.3} s: {:.0} steps/s, {vehicle_steps} vehicle-steps/s",
        steps as f64 / seconds,
    );
}

/// A progress bar on stderr: steps, simulated time, steps per second.
pub struct Progress {
    bar: indicatif::ProgressBar,
    dt: f64,
}

impl Progress {
    pub fn new(steps: u64, dt: f64, vehicles: u32) -> Progress {
        let bar = indicatif::ProgressBar::new(steps);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} steps  {msg}  {per_sec}  eta {eta}",
            )
            .expect("a valid template"),
        );
        bar.set_message(format!("t = 0 s, {vehicles} vehicles"));
        Progress { bar, dt }
    }

    pub fn set(&self, step: u64) {
        self.bar.set_position(step);
        if step.is_multiple_of(100) {
            self.bar
                .set_message(format!("t = {:.0} s", step as f64 * self.dt));
        }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

//! A recording in memory for the page: every step's [`Column`] values (12
//! bytes per vehicle and step: 24 MB for an hour of 55 vehicles at 0.1 s),
//! the figures at every history column, and a [`Player`] per page that
//! plays, pauses, changes speed and seeks.

use std::path::Path;

use platoon_model::metrics::{Figures, Metrics};
use platoon_model::ring::Ring;
use platoon_model::run::RunSpec;
use platoon_recordings::steps::Steps;
use platoon_recordings::{RecordingError, RecordingReader};
use serde::Deserialize;

use crate::picture::{Column, Frame, History, Message, Origin};

/// A recording's complete steps, ready to draw.
#[derive(Debug)]
pub struct Recording {
    /// The run.
    pub spec: RunSpec,
    spec_json: serde_json::Value,
    ring: Ring,
    /// Steps read (0..steps), every one complete.
    pub steps: u64,
    /// Why the file ended early, for a truncated recording.
    pub truncated: Option<String>,
    /// Place, speed and gap of every vehicle at every step, step-major.
    values: Vec<[f32; 3]>,
    /// The time-space history, and the figures at each of its columns.
    history: History,
    figures: Vec<Figures>,
}

impl Recording {
    /// Reads every complete step of the recording at `path` (a truncated
    /// file ends at its last complete step).
    pub fn open(path: &Path) -> Result<Recording, RecordingError> {
        let reader = RecordingReader::open(path)?;
        let spec = reader.spec().clone();
        let ring = spec.roster.ring();
        let mut history = History::of(&spec);
        let mut metrics = Metrics::new(ring, spec.scenario.warmup);
        let n = ring.vehicles as usize;
        let mut values = Vec::new();
        let mut figures = Vec::new();
        let mut steps = Steps::new(reader);
        for step in &mut steps {
            let (k, states) = step?;
            let t = spec.scenario.time(k);
            metrics.observe(t, &states);
            let column = Column::new(ring, k, t, &states);
            values.reserve(n);
            for i in 0..n {
                values.push([column.x[i], column.v[i], column.gap[i]]);
            }
            if history.wants(k) {
                figures.push(metrics.total().figures());
                history.columns.push(column);
            }
        }
        let read = steps.read();
        if read.complete == 0 {
            return Err(RecordingError::Inconsistent {
                path: path.display().to_string(),
                detail: "no complete step to show".into(),
            });
        }
        let mut recording = Recording {
            spec_json: spec.to_json(),
            spec,
            ring,
            steps: read.complete,
            truncated: read.truncated,
            values,
            history,
            figures,
        };
        // The last step has a column too, with the whole run's figures.
        let last = recording.last_step();
        if !recording.history.wants(last) {
            let column = recording.column(last);
            recording.history.columns.push(column);
            recording.figures.push(metrics.total().figures());
        }
        Ok(recording)
    }

    /// The first messages to a page: the run, then the whole history.
    pub fn opening(&self) -> [String; 2] {
        [
            Message::Run {
                origin: Origin::Recording,
                spec: &self.spec_json,
                every: self.history.every,
            }
            .to_text(),
            Message::Columns {
                columns: self.history.columns.iter().collect(),
            }
            .to_text(),
        ]
    }

    /// The column of step k (of the steps read).
    fn column(&self, step: u64) -> Column {
        let n = self.ring.vehicles as usize;
        let row = &self.values[step as usize * n..(step as usize + 1) * n];
        Column {
            step,
            t: self.spec.scenario.time(step),
            x: row.iter().map(|value| value[0]).collect(),
            v: row.iter().map(|value| value[1]).collect(),
            gap: row.iter().map(|value| value[2]).collect(),
        }
    }

    /// The frame of step k (clamped to the steps read).
    pub fn frame(&self, step: u64) -> Frame {
        let step = step.min(self.last_step());
        // The figures of the last history column at or before step k; the
        // last step's are the whole run's.
        let at = match step == self.last_step() {
            true => self.figures.len() - 1,
            false => (step / self.history.every) as usize,
        };
        Frame {
            column: self.column(step),
            figures: self.figures[at],
            since: 0,
            rate: None,
        }
    }

    /// The recording's last step.
    pub fn last_step(&self) -> u64 {
        self.steps - 1
    }
}

/// What a page asks of its view (JSON text, one per message).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum Request {
    /// Play (true) or pause (false).
    Play(bool),
    /// Simulated seconds per second of wall time.
    Speed(f64),
    /// Go to this simulated time (s).
    Seek(f64),
    /// The page has drawn the run's set-up (`true`): a run held for a page
    /// may start. Nothing for a recording's player.
    Ready(bool),
}

impl Request {
    /// Reads a page's message, e.g. `{"seek": 120.5}`.
    pub fn parse(text: &str) -> Result<Request, String> {
        let request: Request = serde_json::from_str(text).map_err(|e| e.to_string())?;
        match request {
            Request::Speed(s) if !(s.is_finite() && s > 0.0 && s <= 1e6) => {
                Err(format!("speed {s}: expected 0 < speed <= 1e6"))
            }
            Request::Seek(t) if !t.is_finite() => Err(format!("seek {t}: expected a time")),
            request => Ok(request),
        }
    }
}

/// One page's playback: where it is, whether it plays, how fast.
#[derive(Debug, Clone, PartialEq)]
pub struct Player {
    /// Simulated time on screen (s).
    pub t: f64,
    /// Whether time moves.
    pub playing: bool,
    /// Simulated seconds per wall second.
    pub speed: f64,
    dt: f64,
    end: f64,
}

impl Player {
    /// A paused player at the start of `recording`, at real-time speed.
    pub fn new(recording: &Recording) -> Player {
        let dt = recording.spec.scenario.dt;
        Player {
            t: 0.0,
            playing: false,
            speed: 1.0,
            dt,
            end: recording.last_step() as f64 * dt,
        }
    }

    /// Obeys a request.
    pub fn obey(&mut self, request: Request) {
        match request {
            Request::Play(playing) => {
                // Play at the end starts over.
                if playing && self.t >= self.end {
                    self.t = 0.0;
                }
                self.playing = playing;
            }
            Request::Speed(speed) => self.speed = speed,
            Request::Seek(t) => self.t = t.clamp(0.0, self.end),
            Request::Ready(_) => {}
        }
    }

    /// `wall` seconds have passed: time moves if playing, and stops at
    /// the end.
    pub fn advance(&mut self, wall: f64) {
        if self.playing {
            self.t = (self.t + wall * self.speed).min(self.end);
            self.playing = self.t < self.end;
        }
    }

    /// The step on screen: the last at or before `t`.
    pub fn step(&self) -> u64 {
        // A hair of tolerance: 12.3 / 0.1 is 122.99999999999999.
        (self.t / self.dt + 1e-9).floor() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_are_read_and_checked() {
        assert_eq!(Request::parse(r#"{"seek":12.5}"#), Ok(Request::Seek(12.5)));
        assert_eq!(Request::parse(r#"{"play":true}"#), Ok(Request::Play(true)));
        assert_eq!(Request::parse(r#"{"speed":4}"#), Ok(Request::Speed(4.0)));
        assert_eq!(
            Request::parse(r#"{"ready":true}"#),
            Ok(Request::Ready(true))
        );
        for bad in [
            r#"{"speed":0}"#,
            r#"{"speed":-1}"#,
            r#"{"jump":1}"#,
            "seek",
            "{}",
        ] {
            assert!(Request::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_player_moves_with_wall_time_only_while_playing() {
        let mut player = Player {
            t: 0.0,
            playing: false,
            speed: 1.0,
            dt: 0.1,
            end: 60.0,
        };
        player.advance(1.0);
        assert_eq!(player.t, 0.0);
        player.obey(Request::Play(true));
        player.obey(Request::Speed(10.0));
        player.advance(0.5);
        assert_eq!((player.t, player.step()), (5.0, 50));
        player.obey(Request::Seek(12.3));
        assert_eq!(player.step(), 123);
        player.obey(Request::Seek(-4.0));
        assert_eq!(player.t, 0.0);
        // The end stops it; play again starts over.
        player.advance(100.0);
        assert_eq!((player.t, player.playing), (60.0, false));
        player.obey(Request::Play(true));
        assert_eq!((player.t, player.playing), (0.0, true));
    }
}

//! `headctl topic hz TOPIC [TYPE]`: receive rate over a sliding window, printed every second like `ros2 topic hz`.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use clap::Args;
use msgs::RosMessage;
use ros2_client::{MessageTypeName, Name};

use super::dds::{self, QosArgs};

/// ros2 topic hz's default window (messages).
const DEFAULT_WINDOW: usize = 10_000;
const REPORT_PERIOD: Duration = Duration::from_secs(1);
const RECEIVE_POLL: Duration = Duration::from_millis(20);
/// Subscription depth: hz counts every sample, so keep a few in case the loop is late.
const HZ_DEPTH: usize = 100;

#[derive(Debug, Args)]
pub struct HzArgs {
    pub topic: String,
    /// Message type (default: the type its publishers announce).
    pub type_name: Option<String>,
    /// Number of most recent messages the statistics are computed over.
    #[arg(long, short = 'w', default_value_t = DEFAULT_WINDOW)]
    pub window: usize,
    /// Stop after this many seconds (default: run until interrupted).
    #[arg(long)]
    pub duration: Option<f64>,
    /// How long to look for a publisher when TYPE is omitted.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub qos: QosArgs,
}

pub fn run(a: HzArgs) -> Result<i32> {
    let topic = dds::absolute_topic(&a.topic)?;
    let timeout = super::seconds(a.timeout, "--timeout")?;
    let duration = a
        .duration
        .map(|d| super::seconds(d, "--duration"))
        .transpose()?;
    if a.window < 2 {
        anyhow::bail!("--window must be at least 2 messages, got {}", a.window);
    }
    let context = dds::context()?;
    let (ty, publishers) = super::resolve_type(&context, &topic, a.type_name.as_deref(), timeout)?;
    let qos = a
        .qos
        .apply(dds::matching_subscription_qos(&publishers, HZ_DEPTH));
    let job = Hz {
        context,
        topic,
        qos,
        window: a.window,
        duration,
    };
    msgs::visit_type(ty.type_name(), job).expect("type came from the msgs crate")
}

struct Hz {
    context: ros2_client::Context,
    topic: String,
    qos: ros2_client::QosProfile,
    window: usize,
    duration: Option<Duration>,
}

impl msgs::TypeVisitor for Hz {
    type Output = Result<i32>;
    fn visit<T: RosMessage>(self) -> Result<i32> {
        let mut node = dds::cli_node(&self.context, "hz")?;
        let name =
            Name::parse(&self.topic).map_err(|e| anyhow::anyhow!("topic {}: {e:?}", self.topic))?;
        let topic =
            node.create_topic(&name, MessageTypeName::new(T::PACKAGE, T::NAME), &self.qos)?;
        let subscription = node
            .create_subscription::<T>(&topic, Some(self.qos.clone()))
            .context("creating the subscription")?;
        let stop = super::stop_flag()?;
        let started = Instant::now();
        let mut stats = RateWindow::new(self.window);
        let mut next_report = Instant::now() + REPORT_PERIOD;
        while !stop.load(std::sync::atomic::Ordering::SeqCst)
            && self.duration.is_none_or(|d| started.elapsed() < d)
        {
            let got = smol::block_on(smol::future::or(
                async { Some(subscription.async_take().await.is_ok()) },
                async {
                    smol::Timer::after(RECEIVE_POLL).await;
                    None
                },
            ));
            if got == Some(true) {
                stats.add(Instant::now());
            }
            if Instant::now() >= next_report {
                next_report += REPORT_PERIOD;
                match stats.summary() {
                    Some(s) => println!("{s}"),
                    None => println!("no new messages"),
                }
            }
        }
        if let Some(s) = stats.summary() {
            println!("{s}");
        }
        Ok(0)
    }
}

/// Arrival times of the last `capacity` messages.
pub struct RateWindow {
    capacity: usize,
    arrivals: VecDeque<Instant>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateSummary {
    pub rate_hz: f64,
    pub min_s: f64,
    pub max_s: f64,
    pub std_dev_s: f64,
    pub window: usize,
}

impl std::fmt::Display for RateSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "average rate: {:.3}\n\tmin: {:.3}s max: {:.3}s std dev: {:.5}s window: {}",
            self.rate_hz, self.min_s, self.max_s, self.std_dev_s, self.window
        )
    }
}

impl RateWindow {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            arrivals: VecDeque::with_capacity(capacity.min(DEFAULT_WINDOW)),
        }
    }

    pub fn add(&mut self, t: Instant) {
        if self.arrivals.len() == self.capacity {
            self.arrivals.pop_front();
        }
        self.arrivals.push_back(t);
    }

    /// Statistics of the intervals between consecutive arrivals; `None` before two messages.
    pub fn summary(&self) -> Option<RateSummary> {
        let intervals: Vec<f64> = self
            .arrivals
            .iter()
            .zip(self.arrivals.iter().skip(1))
            .map(|(a, b)| b.duration_since(*a).as_secs_f64())
            .collect();
        if intervals.is_empty() {
            return None;
        }
        let n = intervals.len() as f64;
        let mean = intervals.iter().sum::<f64>() / n;
        let variance = intervals.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n;
        Some(RateSummary {
            rate_hz: if mean > 0.0 {
                1.0 / mean
            } else {
                f64::INFINITY
            },
            min_s: intervals.iter().copied().fold(f64::INFINITY, f64::min),
            max_s: intervals.iter().copied().fold(0.0, f64::max),
            std_dev_s: variance.sqrt(),
            window: self.arrivals.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_statistics_over_the_window() {
        let t0 = Instant::now();
        let mut w = RateWindow::new(3);
        assert_eq!(w.summary(), None);
        for ms in [0, 100, 300, 400] {
            w.add(t0 + Duration::from_millis(ms));
        }
        // The window keeps 100, 300, 400: intervals 0.2 and 0.1.
        let s = w.summary().unwrap();
        assert_eq!(s.window, 3);
        assert!((s.rate_hz - 1.0 / 0.15).abs() < 1e-9, "{s:?}");
        assert!((s.min_s - 0.1).abs() < 1e-9 && (s.max_s - 0.2).abs() < 1e-9);
        assert!((s.std_dev_s - 0.05).abs() < 1e-9);
        assert!(
            s.to_string()
                .starts_with("average rate: 6.667\n\tmin: 0.100s max: 0.200s"),
            "{s}"
        );
    }
}

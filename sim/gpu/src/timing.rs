//! Per-stage GPU time (opt-in, for `GpuEngine::stage_times` and the bench's
//! `CHUTE_BENCH_STAGES`): a timestamp written inside the compute pass after each stage of
//! a step, so the time between two marks is the device time of the stage between them.
//! Off by default: without a clock the step encodes no query at all.

use std::cell::RefCell;

/// Device features the clock needs (requested by `Gpu::open` where the adapter has them).
pub const FEATURES: wgpu::Features =
    wgpu::Features::TIMESTAMP_QUERY.union(wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES);

/// Timestamps one compute pass can hold (the WebGPU limit of a query set).
pub const MAX_MARKS: u32 = wgpu::QUERY_SET_MAX_QUERIES;

/// Marks written so far, each with the stage that ended there (`None`: a pass started).
pub struct StageClock {
    query_set: wgpu::QuerySet,
    marks: RefCell<Vec<Option<&'static str>>>,
}

impl StageClock {
    /// A clock of [`MAX_MARKS`] timestamps; the device needs
    /// `TIMESTAMP_QUERY | TIMESTAMP_QUERY_INSIDE_PASSES`.
    pub fn new(device: &wgpu::Device) -> StageClock {
        StageClock {
            query_set: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("stage clock"),
                ty: wgpu::QueryType::Timestamp,
                count: MAX_MARKS,
            }),
            marks: RefCell::new(Vec::new()),
        }
    }

    /// Marks the start of a compute pass (no stage ends here).
    pub fn start(&self, pass: &mut wgpu::ComputePass) {
        self.write(pass, None);
    }

    /// Marks the end of `stage` (and the start of the next one).
    pub fn mark(&self, pass: &mut wgpu::ComputePass, stage: &'static str) {
        self.write(pass, Some(stage));
    }

    /// Marks past the query set are dropped; `overflowed` reports them.
    fn write(&self, pass: &mut wgpu::ComputePass, stage: Option<&'static str>) {
        let mut marks = self.marks.borrow_mut();
        if (marks.len() as u32) < MAX_MARKS {
            pass.write_timestamp(&self.query_set, marks.len() as u32);
        }
        marks.push(stage);
    }

    /// True when more marks were asked for than the query set holds.
    pub fn overflowed(&self) -> bool {
        self.marks.borrow().len() as u32 > MAX_MARKS
    }

    /// Copies the written timestamps into `destination` (`QUERY_RESOLVE`, 8 B each).
    pub fn resolve(&self, encoder: &mut wgpu::CommandEncoder, destination: &wgpu::Buffer) {
        let count = self.marks.borrow().len() as u32;
        if count > 0 {
            encoder.resolve_query_set(&self.query_set, 0..count.min(MAX_MARKS), destination, 0);
        }
    }

    /// Device time per stage, in order of first appearance, from the resolved `ticks` and
    /// the queue's nanoseconds per tick.
    pub fn stage_times(&self, ticks: &[u64], period_ns: f32) -> Vec<StageTime> {
        let mut intervals: Vec<(&'static str, Vec<f64>)> = Vec::new();
        let marks = self.marks.borrow();
        for (k, stage) in marks.iter().enumerate().take(ticks.len()).skip(1) {
            let Some(stage) = stage else { continue };
            let dt = ticks[k].wrapping_sub(ticks[k - 1]) as f64 * period_ns as f64 * 1e-9;
            match intervals.iter_mut().find(|(s, _)| s == stage) {
                Some(entry) => entry.1.push(dt),
                None => intervals.push((stage, vec![dt])),
            }
        }
        intervals
            .into_iter()
            .map(|(stage, mut dts)| {
                dts.sort_by(f64::total_cmp);
                StageTime {
                    stage,
                    runs: dts.len(),
                    seconds: dts.iter().sum(),
                    median_seconds: dts[dts.len() / 2],
                }
            })
            .collect()
    }
}

/// The device time of one stage over a timed call.
#[derive(Debug, Clone, Copy)]
pub struct StageTime {
    /// Stage name, as `pipeline.rs` marks it.
    pub stage: &'static str,
    /// Times the stage ran (dispatch groups between two marks).
    pub runs: usize,
    /// Total seconds.
    pub seconds: f64,
    /// Median seconds of one run: robust to the process being descheduled during a few
    /// runs on a loaded machine (llvmpipe), but blind to the rare rebuild runs.
    pub median_seconds: f64,
}

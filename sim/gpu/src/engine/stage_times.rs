//! `GpuEngine::stage_times`: device time per stage of a call (opt-in; see `timing.rs`).

use chute_model::engine::{Engine, EngineError};

use super::GpuEngine;
use crate::timing::{StageClock, StageTime, FEATURES, MAX_MARKS};

/// Marks of one step: kick_drift, decide, cell list, neighbour list, forces.
const MARKS_PER_STEP: u64 = 5;

impl GpuEngine {
    /// Runs `steps` steps as `step(steps, false)` does, with a timestamp after each stage,
    /// and returns the device time of each stage over the call (the cell-list and
    /// neighbour-list stages count their empty dispatches on steps without a rebuild).
    /// `Device` error when the adapter has no timestamp queries inside passes; `Capacity`
    /// when `steps` needs more timestamps than one query set holds (about 800 steps) or a
    /// list grew during the call (which reruns it: time again).
    pub fn stage_times(&mut self, steps: u64) -> Result<Vec<StageTime>, EngineError> {
        if !self.gpu.device.features().contains(FEATURES) {
            return Err(EngineError::Device(format!(
                "{} has no timestamp queries inside compute passes",
                self.gpu.description
            )));
        }
        let submissions = steps.div_ceil(crate::pipeline::STEPS_PER_SUBMISSION);
        if MARKS_PER_STEP * steps + 3 + submissions > MAX_MARKS as u64 {
            return Err(EngineError::Capacity(format!(
                "{steps} steps need more than the {MAX_MARKS} timestamps of a query set"
            )));
        }
        let capacity = self.neighbour_capacity();
        self.clock = Some(StageClock::new(&self.gpu.device));
        let run = self.step(steps, false);
        let clock = self.clock.take().expect("the clock set above");
        run?;
        if clock.overflowed() || self.neighbour_capacity() != capacity {
            return Err(EngineError::Capacity(
                "the neighbour lists grew during the timed call: time again".into(),
            ));
        }
        let bytes = 8 * MAX_MARKS as u64;
        let resolved = self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("stage clock ticks"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        clock.resolve(&mut enc, &resolved);
        self.gpu.queue.submit([enc.finish()]);
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&self.read_buffer(&resolved, bytes));
        Ok(clock.stage_times(&ticks, self.gpu.queue.get_timestamp_period()))
    }
}

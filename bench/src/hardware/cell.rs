//! The simulated conveyor cell's sensors as the plant process sends them.

use rtcd_hal::wire::{rel_flags, ConveyorSensors};
use rtcd_sim::conveyor::ConveyorCell;

/// A sample of the cell's sensors, as the plant process and the lockstep run send it.
pub fn conveyor_sample(cell: &mut ConveyorCell, applied_report_seq: u64) -> ConveyorSensors {
    let r = cell.sense();
    let mut flags = 0;
    if cell.params().sensor_has_flag {
        flags |= rel_flags::FLAG_AVAILABLE;
        if r.rel_saturated {
            flags |= rel_flags::SATURATED;
        }
    }
    ConveyorSensors {
        belt_counts: r.belt_counts,
        table_counts: r.table_counts,
        rel_e_m: r.rel_e_m,
        rel_flags: flags,
        workpiece_count: r.workpiece_count,
        applied_report_seq,
        ..Default::default()
    }
}

//! Nothing is allocated inside the step loop: an observer called from inside the loop
//! reads a counting global allocator. A transient run is two loops, the accuracy's
//! companion at h/2 and the run at h (`sim_core::accuracy`); what the second one sets up
//! between them is the one change of the count allowed. The count is per thread, so what the test harness's
//! own threads allocate meanwhile does not count against the run.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use sim_core::{Flow, Observer, TraceRow, preset};

struct Counting;

thread_local! {
    // A const-initialised Cell: reading or bumping it never allocates.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    // After the thread's locals are torn down there is nothing left to count.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Records the allocation count at the first and the latest callback, and how many times
/// it changed from one callback to the next.
struct Watch {
    first: Option<usize>,
    latest: usize,
    callbacks: usize,
    changes: usize,
}

impl Watch {
    fn mark(&mut self) {
        let now = ALLOCATIONS.with(Cell::get);
        if self.first.is_some() && now != self.latest {
            self.changes += 1;
        }
        self.first.get_or_insert(now);
        self.latest = now;
        self.callbacks += 1;
    }
}

impl Observer for Watch {
    fn sample(&mut self, _row: &TraceRow) {
        self.mark();
    }
    fn progress(&mut self, _fraction_done: f64) -> Flow {
        self.mark();
        Flow::Continue
    }
}

#[test]
fn the_step_loop_does_not_allocate() {
    // pid-disconnect: profile breakpoints, load steps, PID cut-outs and disturbances.
    for name in ["pid-disconnect", "characteristic-table1"] {
        let p = preset(name).unwrap();
        let scenario = p.scenario.validate().unwrap();
        let mut watch = Watch {
            first: None,
            latest: 0,
            callbacks: 0,
            changes: 0,
        };
        // The companion's loop, then the run's: one change between them.
        let mut loops = 2;
        match p.analysis {
            sim_core::Analysis::Transient => {
                sim_core::run(&scenario, &mut watch).unwrap();
            }
            sim_core::Analysis::Characteristic => {
                // Each curve allocates its list of points once; watch one run's steps.
                let mut one = scenario.into_scenario();
                one.characteristic.input_rpm = vec![4300.0];
                one.characteristic.load_torque_nm = vec![0.0, 80.0];
                // Steps of 10 µs: enough progress reports inside one run to watch.
                one.solver.step_s = Some(1e-5);
                let one = one.validate().unwrap();
                sim_core::characteristic(&one, &mut watch).unwrap();
                loops = 1;
            }
        }
        assert!(
            watch.callbacks > 50,
            "{name}: {} callbacks",
            watch.callbacks
        );
        assert_eq!(
            watch.changes,
            loops - 1,
            "{name}: allocations inside the step loop ({} to {})",
            watch.first.unwrap(),
            watch.latest
        );
    }
}

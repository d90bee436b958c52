//! The ensemble's loop: L scenarios of a batch step together, one per vector lane of the
//! drive's [`PlantLanes::rk4_step`], and each keeps its own clock, inputs, GCU, trace and
//! judges, as the single run's loop (`mod.rs`) does for one, in the same order and with
//! the same operations. Lanes may differ in every parameter, profile, cut-out window,
//! step, duration and output interval.
//!
//! What every lane does at every step is vector code: the inputs from the profiles' lines,
//! the statistics, the drive's step, the stability check. A step that holds a cusp of the
//! ripple the single run splits there, an RK4 step a part (`parts::step_parts`); when a
//! lane's step does, the lanes step a part at a time, a vector step each, the lanes that
//! split taking their parts and the others their whole step in the first
//! (`Lanes::step_in_parts`; of b737-mission's steps about 2 % split at 10 µs, 23 % at
//! 0.1 ms). What a lane does at its own events (a GCU tick, a trace sample, a progress
//! report, its end) is its scalar code;
//! the loop steps all lanes in lockstep up to the nearest event of any lane, then serves
//! the lanes whose event it is. The monitor's per-step judges, which nothing in the run
//! reads back, see each lane's steps a record block at a time (`Member::replay`), in
//! the order the single run shows them. A lane that ends, fails or is cancelled takes the
//! next scenario of the batch.

use super::parts::{
    Events, Gcu, Prepared, Start, finish, progress_every, report, step_parts, unstable,
};
use super::{Kernel, Outcome, SimError};
use crate::Observer;
use crate::drive::ensemble::{InputLanes, PlantLanes, StateLanes};
use crate::drive::{Load, State};
use crate::hydraulics::Ripple;
use crate::metrics::{Monitor, StatsLanes};
use crate::numerics::f64s::{F64s, Mask};
use crate::numerics::lanes::{MulAdd, Separate};
use crate::profile::{InputLines, InputSchedule, LineLanes};
use crate::validate::ValidScenario;

/// How many scenarios the ensemble steps at once with this kernel: 8 in AVX-512's
/// 512-bit registers, 4 in AVX2's 256-bit ones, 2 in the 128-bit registers every x86-64
/// has.
pub fn lanes_for(kernel: Kernel) -> usize {
    match kernel {
        Kernel::Fused(fused) if fused.avx512() => 8,
        Kernel::Fused(_) => 4,
        Kernel::Separate => 2,
    }
}

/// The batch's fixed-step runs at each scenario's step, in the lanes, without their
/// accuracy: what [`run_many_on`](super::run_many_on) runs the companions and then the
/// runs with (it checks that there is one observer per scenario).
pub(super) fn run_many_fixed_on<O: Observer>(
    kernel: Kernel,
    scenarios: &[&ValidScenario],
    observers: &mut [O],
) -> Vec<Result<Outcome, SimError>> {
    let mut outcomes: Vec<Option<Result<Outcome, SimError>>> =
        scenarios.iter().map(|_| None).collect();
    for group in series_groups(scenarios) {
        let batch = Batch {
            scenarios,
            members: &group,
        };
        match kernel {
            // SAFETY: a `Fused` exists only once `Fused::detect` has found FMA (and with
            // it AVX2 on every CPU that has FMA), and says AVX-512 only where it found
            // that too.
            #[cfg(target_arch = "x86_64")]
            Kernel::Fused(fused) if fused.avx512() => unsafe {
                ensemble_avx512(fused, &batch, observers, &mut outcomes)
            },
            #[cfg(target_arch = "x86_64")]
            Kernel::Fused(fused) => unsafe {
                ensemble_avx2(fused, &batch, observers, &mut outcomes)
            },
            _ => ensemble::<_, _, 2>(Separate, &batch, observers, &mut outcomes),
        }
    }
    outcomes
        .into_iter()
        .map(|outcome| outcome.expect("every scenario ran"))
        .collect()
}

/// The batch's scenarios grouped by the ripple series they need (the piston count, or
/// none with ripple off): lanes share it. In order of first appearance.
fn series_groups(scenarios: &[&ValidScenario]) -> Vec<Vec<usize>> {
    let mut groups: Vec<((u32, bool), Vec<usize>)> = Vec::new();
    for (i, scenario) in scenarios.iter().enumerate() {
        let h = &scenario.scenario().hydraulics;
        let key = (if h.ripple { h.pistons } else { 0 }, h.ripple);
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, members)) => members.push(i),
            None => groups.push((key, vec![i])),
        }
    }
    groups.into_iter().map(|(_, members)| members).collect()
}

/// The scenarios of one ripple series: indices into the batch.
struct Batch<'a, 'b> {
    scenarios: &'a [&'b ValidScenario],
    members: &'a [usize],
}

/// [`ensemble`] in AVX2's 256-bit registers, 4 lanes, with FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn ensemble_avx2<O: Observer>(
    fused: crate::numerics::lanes::Fused,
    batch: &Batch,
    observers: &mut [O],
    outcomes: &mut [Option<Result<Outcome, SimError>>],
) {
    ensemble::<_, _, 4>(fused, batch, observers, outcomes)
}

/// [`ensemble`] in AVX-512's 512-bit registers, 8 lanes, with FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn ensemble_avx512<O: Observer>(
    fused: crate::numerics::lanes::Fused,
    batch: &Batch,
    observers: &mut [O],
    outcomes: &mut [Option<Result<Outcome, SimError>>],
) {
    ensemble::<_, _, 4>(fused, batch, observers, outcomes)
}

/// How many steps of observations the loop keeps before the monitors see them.
const RECORDS: usize = 256;

/// What the monitor observes at one step (ω_out, f, f − f_ref, x), in every lane.
#[derive(Clone, Copy)]
struct Observed<const L: usize> {
    omega_out: F64s<L>,
    frequency: F64s<L>,
    error: F64s<L>,
    x: F64s<L>,
}

/// Runs a batch of one ripple series L lanes at a time, each outcome into `outcomes` at
/// its scenario's index.
#[inline(always)]
fn ensemble<M: MulAdd, O: Observer, const L: usize>(
    m: M,
    batch: &Batch,
    observers: &mut [O],
    outcomes: &mut [Option<Result<Outcome, SimError>>],
) {
    let prepared: Vec<Prepared> = batch
        .members
        .iter()
        .map(|&i| Prepared::new(batch.scenarios[i]))
        .collect();
    let ripple = prepared[0].plant.ripple;
    // Without ripple there are no cusps, and no step is split.
    let ripple_on = batch.scenarios[batch.members[0]]
        .scenario()
        .hydraulics
        .ripple;
    let mut queue = batch.members.iter().zip(&prepared);
    let idle = Idle::new();

    let mut members: [Option<Member>; L] = std::array::from_fn(|_| None);
    let mut lanes = Lanes::<L>::new();
    let mut records: Vec<Observed<L>> = Vec::with_capacity(RECORDS);

    loop {
        // The lanes whose step is an event: their events, their ends, and the next
        // scenarios into the lanes that end.
        for (i, slot) in members.iter_mut().enumerate() {
            loop {
                if slot.is_none() {
                    match queue.next() {
                        Some((&index, prepared)) => {
                            let scenario = batch.scenarios[index];
                            *slot = Some(Member::new(
                                index,
                                scenario,
                                prepared,
                                &mut lanes,
                                i,
                                records.len(),
                            ));
                        }
                        None => {
                            idle.fill(&mut lanes, i);
                            break;
                        }
                    }
                }
                let member = slot.as_mut().expect("a lane with a scenario");
                if member.n < member.next {
                    break;
                }
                let observer = &mut observers[member.index];
                match member.at_event(&mut lanes, i, observer) {
                    Ok(true) => break,
                    ended => {
                        let member = slot.take().expect("a lane with a scenario");
                        let index = member.index;
                        outcomes[index] = Some(ended.and_then(|_| {
                            member.finish(&records, &lanes, i, &mut observers[index])
                        }));
                    }
                }
            }
        }
        let Some(run) = members.iter().flatten().map(|m| m.next - m.n).min() else {
            return;
        };
        let run = run.min((RECORDS - records.len()) as u64);

        // Every lane `run` steps on, unless one fails first.
        let mut taken = 0;
        while taken < run {
            records.push(lanes.observe());
            let splits = lanes.splits(&ripple, ripple_on, &mut members);
            let stable = lanes.step(m, &ripple, &mut members, &splits);
            taken += 1;
            if !stable.all() {
                for (i, slot) in members.iter_mut().enumerate() {
                    if !stable.0[i]
                        && let Some(member) = slot.take()
                    {
                        outcomes[member.index] = Some(Err(unstable(&lanes.y.get(i), lanes.t.0[i])));
                    }
                }
                break;
            }
        }
        for member in members.iter_mut().flatten() {
            member.n += taken;
        }
        if records.len() == RECORDS {
            for (i, member) in members.iter_mut().enumerate() {
                if let Some(member) = member {
                    member.replay(&records, i);
                }
            }
            records.clear();
        }
    }
}

/// The lanes whose next step holds a cusp of the ripple or a profile breakpoint, and the
/// times from the step's start at which it is cut (`sim::cuts_within`, from
/// [`Plant::cusps_within`](crate::drive::Plant::cusps_within) and
/// `InputSchedule::breakpoint_within`): the single run splits such a step there, and so
/// does the lane.
struct Splits<const L: usize> {
    lanes: Mask<L>,
    cuts: [[f64; 3]; L],
}

impl<const L: usize> Splits<L> {
    const NONE: Splits<L> = Splits {
        lanes: Mask([false; L]),
        cuts: [[0.0; 3]; L],
    };
}

/// What every lane holds, as vectors: the drive, the state, the inputs at the step's
/// start, middle and end, the profiles' lines, the clock, the held command and the
/// statistics.
struct Lanes<const L: usize> {
    plants: PlantLanes<L>,
    y: StateLanes<L>,
    inputs: [InputLanes<L>; 3],
    /// The inputs the next step starts from: the end's, but at a breakpoint the
    /// profiles' value there, where the end has their left limit.
    next: InputLanes<L>,
    /// N2 at the step's start and the next's, rpm.
    n2: F64s<L>,
    n2_next: F64s<L>,
    lines: LineLanes<L>,
    t: F64s<L>,
    steps_done: F64s<L>,
    x_cmd: F64s<L>,
    hz_per_rad: F64s<L>,
    frequency_ref: F64s<L>,
    stats: StatsLanes<L>,
    /// Lanes with no scenario (they step the idle drive; nothing reads them).
    idle: Mask<L>,
}

impl<const L: usize> Lanes<L> {
    fn new() -> Lanes<L> {
        Lanes {
            plants: PlantLanes::default(),
            y: StateLanes::ZERO,
            inputs: [InputLanes::ZERO; 3],
            next: InputLanes::ZERO,
            n2: F64s::ZERO,
            n2_next: F64s::ZERO,
            lines: LineLanes::none(),
            t: F64s::ZERO,
            steps_done: F64s::ZERO,
            x_cmd: F64s::ZERO,
            hz_per_rad: F64s::ZERO,
            frequency_ref: F64s::ZERO,
            stats: StatsLanes::new(),
            idle: Mask([true; L]),
        }
    }

    /// (N2, ω_in, α_in, P_L) of lane i at its step's start.
    fn start(&self, i: usize) -> (f64, f64, f64, f64) {
        let u = &self.inputs[0];
        (self.n2.0[i], u.omega_in.0[i], u.alpha_in.0[i], u.power.0[i])
    }

    /// The single run's observations at the step's start, in every lane: the
    /// statistics' here, the monitor's for later.
    #[inline(always)]
    fn observe(&mut self) -> Observed<L> {
        let p = &self.plants;
        let (y, u) = (&self.y, &self.inputs[0]);
        // `Plant::output_omega`: a multiply and a multiply-add as there, unfused.
        let omega_out = p.carrier_ratio() * u.omega_in + p.ring_ratio() * y.omega_m;
        let frequency = omega_out * self.hz_per_rad;
        let error = frequency - self.frequency_ref;
        self.stats.observe(frequency, error, y.p, y.x);
        Observed {
            omega_out,
            frequency,
            error,
            x: y.x,
        }
    }

    /// Which lanes' next steps hold a cusp of the ripple or a profile breakpoint, and
    /// where: for the cusps, the vector test that rules most lanes out, then the single
    /// run's own search in the lanes it leaves; for a breakpoint, the lines' span, then
    /// the lane's own schedule (`InputSchedule::breakpoint_within`, as the single run
    /// asks it) in the lanes whose step leaves the span.
    #[inline(always)]
    fn splits(
        &self,
        ripple: &Ripple,
        ripple_on: bool,
        members: &mut [Option<Member>; L],
    ) -> Splits<L> {
        let mut splits = Splits::NONE;
        let start = &self.inputs[0];
        let may = if ripple_on {
            self.plants
                .may_cross_cusps(ripple, &self.y, start)
                .and(!self.idle)
        } else {
            Mask([false; L])
        };
        let h = self.plants.h();
        let t_end = (self.steps_done + 1.0) * h;
        let inside = self.lines.cover(self.t, t_end).or(self.idle);
        if may.any() || !inside.all() {
            for (i, slot) in members.iter_mut().enumerate() {
                if let Some(member) = slot
                    && (may.0[i] || !inside.0[i])
                {
                    let h = h.0[i];
                    let cusps = if may.0[i] {
                        member.prepared.plant.cusps_within(
                            &self.y.get(i),
                            start.omega_in.0[i],
                            start.alpha_in.0[i],
                            h,
                        )
                    } else {
                        [h, h]
                    };
                    let breakpoint = member
                        .profiles
                        .breakpoint_within(self.t.0[i], t_end.0[i], h);
                    splits.lanes.0[i] = cusps[0] < h || breakpoint < h;
                    splits.cuts[i] = super::cuts_within(cusps, breakpoint);
                }
            }
        }
        splits
    }

    /// The inputs at the middle and the end of every lane's next step, and those the step
    /// after starts from (`InputSchedule::step`): from the lines where both times lie
    /// inside the lane's span, which is nearly always, and elsewhere from the lane's
    /// cursors, which also give its next lines; t_mid and t_end are the step's, or a
    /// part's. In the lanes `skip` holds, which take no part now, from the lines alone:
    /// nothing reads those, and their cursors stay where they are.
    #[inline(always)]
    fn inputs<M: MulAdd>(
        &mut self,
        m: M,
        members: &mut [Option<Member>; L],
        t_mid: F64s<L>,
        t_end: F64s<L>,
        skip: Mask<L>,
    ) {
        let [_, omega_in_mid, alpha_in_mid, power_mid] = self.lines.at(m, t_mid);
        let [n2_end, omega_in_end, alpha_in_end, power_end] = self.lines.at(m, t_end);
        self.inputs[1] = InputLanes {
            omega_in: omega_in_mid,
            alpha_in: alpha_in_mid,
            power: power_mid,
        };
        self.inputs[2] = InputLanes {
            omega_in: omega_in_end,
            alpha_in: alpha_in_end,
            power: power_end,
        };
        self.next = self.inputs[2];
        self.n2_next = n2_end;
        let covered = self.lines.cover(t_mid, t_end).or(self.idle).or(skip);
        if !covered.all() {
            for (i, slot) in members.iter_mut().enumerate() {
                if let Some(member) = slot
                    && !covered.0[i]
                {
                    let [mid, end, next] = member.profiles.step(m, t_mid.0[i], t_end.0[i]);
                    self.lines.set(i, member.profiles.lines());
                    let (_, omega_in, alpha_in, power) = mid;
                    self.inputs[1].set(i, omega_in, alpha_in, power);
                    let (_, omega_in, alpha_in, power) = end;
                    self.inputs[2].set(i, omega_in, alpha_in, power);
                    let (n2, omega_in, alpha_in, power) = next;
                    self.next.set(i, omega_in, alpha_in, power);
                    self.n2_next.0[i] = n2;
                }
            }
        }
    }

    /// Every lane's step, its energy, and the clock on to its end; whether each lane's
    /// state stayed stable (MODEL.md §6). By parts when some lane's step holds a cusp of
    /// the ripple (`splits`).
    #[inline(always)]
    fn step<M: MulAdd>(
        &mut self,
        m: M,
        ripple: &Ripple,
        members: &mut [Option<Member>; L],
        splits: &Splits<L>,
    ) -> Mask<L> {
        #[cfg(test)]
        tests::tap_splits(splits.lanes, self.idle);
        if splits.lanes.any() {
            self.step_in_parts(m, ripple, members, splits);
        } else {
            let h = self.plants.h();
            let t_end = (self.steps_done + 1.0) * h;
            self.inputs(m, members, self.t + h * 0.5, t_end, Mask([false; L]));
            let [start, mid, end] = &self.inputs;
            let flows = self
                .plants
                .rk4_step(m, ripple, &mut self.y, self.x_cmd, [start, mid, end]);
            self.stats.add_energy(&flows);
        }
        self.inputs[0] = self.next;
        self.n2 = self.n2_next;
        self.steps_done = self.steps_done + 1.0;
        self.t = self.steps_done * self.plants.h();
        self.plants.stable(&self.y).or(self.idle)
    }

    /// The step when some lanes split theirs at the ripple's cusps or a breakpoint: a
    /// vector step a part, up to four. A lane that splits takes its parts ([`step_parts`]) as the single
    /// run's `split_step` does: each part's length, its inputs at its own middle and end,
    /// its energy h_part/6 times its sums, the next part from its end's inputs. A lane
    /// that does not takes the whole step as the first part (the same operations as a
    /// whole step: h/6 is its sixth) and keeps it through the others.
    #[inline(always)]
    fn step_in_parts<M: MulAdd>(
        &mut self,
        m: M,
        ripple: &Ripple,
        members: &mut [Option<Member>; L],
        splits: &Splits<L>,
    ) {
        let h = self.plants.h();
        let t_end = (self.steps_done + 1.0) * h;
        // Part k of each lane from from[k] to until[k] (times from t), ending at clock
        // time until_t[k]; none where from[k] = until[k].
        let mut from = [F64s::ZERO; 4];
        let mut until = [h, F64s::ZERO, F64s::ZERO, F64s::ZERO];
        let mut until_t = [t_end, F64s::ZERO, F64s::ZERO, F64s::ZERO];
        // (Only lanes with a scenario split.)
        let split_lanes = || (0..L).filter(|&i| splits.lanes.0[i]);
        for i in split_lanes() {
            let (parts, count) = step_parts(splits.cuts[i], (self.t.0[i], t_end.0[i], h.0[i]));
            for (k, &(start, end, end_t)) in parts[..count].iter().enumerate() {
                (from[k].0[i], until[k].0[i], until_t[k].0[i]) = (start, end, end_t);
            }
        }
        for k in 0..4 {
            let part = until[k].gt(from[k]);
            if !part.any() {
                break;
            }
            for i in split_lanes().filter(|&i| part.0[i]) {
                let plant = &members[i]
                    .as_ref()
                    .expect("a lane that splits")
                    .prepared
                    .plant;
                let length = until[k].0[i] - from[k].0[i];
                self.plants.set_step(i, &plant.step_size(length));
            }
            let t_mid = self.t + F64s::splat(0.5) * (from[k] + until[k]);
            self.inputs(m, members, t_mid, until_t[k], !part);
            let y_start = self.y;
            let [start, mid, end] = &self.inputs;
            let flows = self
                .plants
                .rk4_step(m, ripple, &mut self.y, self.x_cmd, [start, mid, end]);
            self.stats
                .add_part_energy(&flows, self.plants.sixth(), part);
            self.y = StateLanes::select(part, &self.y, &y_start);
            self.inputs[0] = InputLanes::select(part, &self.next, &self.inputs[0]);
            self.n2 = part.select(self.n2_next, self.n2);
        }
        for i in split_lanes() {
            let plant = &members[i]
                .as_ref()
                .expect("a lane that splits")
                .prepared
                .plant;
            self.plants.set_step(i, &plant.step_size(h.0[i]));
        }
        // The step's end: what the last part of each lane left.
        self.next = self.inputs[0];
        self.n2_next = self.n2;
    }
}

/// The default scenario's drive, on speed at its start with its inputs held: what a lane
/// with no scenario steps, so that it stays finite and in range.
struct Idle {
    prepared: Prepared,
    y: State,
    x_cmd: f64,
    omega_in: f64,
    power: f64,
}

impl Idle {
    fn new() -> Idle {
        let scenario = crate::Scenario::default()
            .validate()
            .expect("the default scenario is valid");
        let prepared = Prepared::new(&scenario);
        let plant = &prepared.plant;
        let n2 = scenario.scenario().engine.n2_rpm[0][1];
        let omega_in = plant.input_omega(n2);
        let power = scenario.scenario().load.power_kw[0][1] * 1e3;
        let on_speed = plant.on_speed(omega_in, Load::Power(power));
        Idle {
            y: plant.initial_state(&on_speed),
            x_cmd: on_speed.actuator_m,
            omega_in,
            power,
            prepared,
        }
    }

    /// Lane i idle: the default drive, its state and held inputs, lines that hold always.
    fn fill<const L: usize>(&self, lanes: &mut Lanes<L>, i: usize) {
        lanes
            .plants
            .set(i, &self.prepared.plant, self.prepared.steps.h);
        lanes.y.set(i, &self.y);
        for u in &mut lanes.inputs {
            u.set(i, self.omega_in, 0.0, self.power);
        }
        let mut lines = InputLines::NONE;
        lines.from = f64::NEG_INFINITY;
        lines.until = f64::INFINITY;
        lines.omega_in = (self.omega_in, 0.0);
        lines.power = (self.power, 0.0);
        lanes.lines.set(i, &lines);
        lanes.x_cmd.0[i] = self.x_cmd;
        lanes.t.0[i] = 0.0;
        lanes.steps_done.0[i] = 0.0;
        lanes.idle.0[i] = true;
    }
}

/// One scenario's run in a lane: its clock in steps, its cursors, GCU, monitor and
/// events; the rest of its state is the lane's.
struct Member<'a> {
    /// The scenario's index in the batch.
    index: usize,
    prepared: &'a Prepared,
    profiles: InputSchedule<'a>,
    gcu: Gcu<'a>,
    monitor: Monitor,
    events: Events,
    progress_every: u64,
    /// The step the lane is at: its events and observations at n are next.
    n: u64,
    /// The next step with an event, or the last step.
    next: u64,
    /// Where this run's unreplayed observations begin in the records, and their step.
    record_from: usize,
    record_n: u64,
    /// The GCU ticks since then: (step, whether the command saturated).
    ticks: Vec<(u64, bool)>,
}

impl<'a> Member<'a> {
    /// The run of `scenario` in lane i, from its start; its observations begin at
    /// `records` in the records.
    fn new<const L: usize>(
        index: usize,
        scenario: &ValidScenario,
        prepared: &'a Prepared,
        lanes: &mut Lanes<L>,
        i: usize,
        records: usize,
    ) -> Member<'a> {
        let mut profiles = prepared.profile_inputs();
        let Start {
            y,
            gcu,
            monitor,
            stats: _,
            inputs: (n2, omega_in, alpha_in, power),
        } = Start::new(scenario, prepared, &mut profiles);
        let steps = prepared.steps;
        lanes.plants.set(i, &prepared.plant, steps.h);
        lanes.y.set(i, &y);
        lanes.inputs[0].set(i, omega_in, alpha_in, power);
        lanes.n2.0[i] = n2;
        lanes.lines.set(i, profiles.lines());
        lanes.t.0[i] = 0.0;
        lanes.steps_done.0[i] = 0.0;
        lanes.x_cmd.0[i] = gcu.x_cmd;
        lanes.hz_per_rad.0[i] = gcu.hz_per_rad;
        lanes.frequency_ref.0[i] = gcu.frequency_hz;
        lanes.stats.reset(i, steps.h);
        lanes.idle.0[i] = false;
        let progress_every = progress_every(&steps);
        Member {
            index,
            prepared,
            profiles,
            gcu,
            monitor,
            events: Events::new(&steps, progress_every),
            progress_every,
            n: 0,
            next: 0,
            record_from: records,
            record_n: 0,
            ticks: Vec::new(),
        }
    }

    /// The lane's events at its step n, as the single run's loop has them: a progress
    /// report, a GCU tick, a trace sample. Whether the run goes on (`false` at its last
    /// step).
    fn at_event<const L: usize>(
        &mut self,
        lanes: &mut Lanes<L>,
        i: usize,
        observer: &mut impl Observer,
    ) -> Result<bool, SimError> {
        let (plant, steps) = (&self.prepared.plant, &self.prepared.steps);
        let n = self.n;
        let start = lanes.start(i);
        let t = lanes.t.0[i];
        let events = &mut self.events;
        if n == events.next {
            if n == events.progress {
                events.progress += self.progress_every;
                report(observer, n, steps)?;
            }
            if n == events.tick {
                events.tick += steps.gcu;
                let saturated = self
                    .gcu
                    .tick(n, lanes.y.theta_out.0[i], start.0, plant, t)?;
                self.ticks.push((n, saturated));
                lanes.x_cmd.0[i] = self.gcu.x_cmd;
            }
            if n == events.sample {
                events.sample += steps.output;
                self.gcu
                    .sample(plant, &lanes.y.get(i), start, t, observer)?;
            }
            events.update();
        }
        self.next = events.next.min(steps.total);
        Ok(n < steps.total)
    }

    /// The monitor sees the lane's observations since the last replay, with the GCU
    /// ticks between them, in the single run's order: a step's tick before its
    /// observation.
    fn replay<const L: usize>(&mut self, records: &[Observed<L>], i: usize) {
        let records = &records[self.record_from..];
        let mut from = 0;
        let mut replayed = 0;
        for &(tick, saturated) in &self.ticks {
            // The tick comes before its step's observation.
            let until = (tick - self.record_n) as usize;
            if until > records.len() {
                break;
            }
            observe(
                &mut self.monitor,
                &records[from..until],
                self.record_n + from as u64,
                i,
            );
            self.monitor.command_saturated(tick, saturated);
            (from, replayed) = (until, replayed + 1);
        }
        observe(
            &mut self.monitor,
            &records[from..],
            self.record_n + from as u64,
            i,
        );
        self.ticks.drain(..replayed);
        self.record_from = 0;
        self.record_n = self.n;
    }

    /// The run's end at its last step, in lane i: the monitor's last observations, the
    /// last step's own, and the outcome.
    fn finish<const L: usize>(
        mut self,
        records: &[Observed<L>],
        lanes: &Lanes<L>,
        i: usize,
        observer: &mut impl Observer,
    ) -> Result<Outcome, SimError> {
        self.replay(records, i);
        let plant = &self.prepared.plant;
        let y = lanes.y.get(i);
        let (_, omega_in, _, _) = lanes.start(i);
        let omega_out = plant.output_omega(omega_in, y[crate::drive::OMEGA_M]);
        let frequency = omega_out * self.gcu.hz_per_rad;
        let error = frequency - self.gcu.frequency_hz;
        let mut stats = lanes.stats.lane(i);
        stats.observe(frequency, error, y[crate::drive::P], y[crate::drive::X]);
        self.monitor
            .observe(self.n, omega_out, frequency, error, y[crate::drive::X]);
        observer.progress(1.0);
        finish(self.monitor, &stats, plant, &y, omega_in, lanes.t.0[i])
    }
}

/// Lane i's observations of consecutive steps from n0 to the monitor.
#[inline(always)]
fn observe<const L: usize>(monitor: &mut Monitor, records: &[Observed<L>], n0: u64, i: usize) {
    for (n, r) in (n0..).zip(records) {
        monitor.observe(
            n,
            r.omega_out.0[i],
            r.frequency.0[i],
            r.error.0[i],
            r.x.0[i],
        );
    }
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;

    use super::*;
    use crate::numerics::lanes::Fused;
    use crate::{NullObserver, Scenario, preset};

    thread_local! {
        /// (lane-steps, those split, steps in which some lanes split and some not), counted
        /// on this thread (each test runs on its own).
        static SPLITS: Cell<(u64, u64, u64)> = const { Cell::new((0, 0, 0)) };
    }

    /// The loop's test hook: which of the lanes with a scenario split this step.
    pub(super) fn tap_splits<const L: usize>(split: Mask<L>, idle: Mask<L>) {
        let running = idle.0.iter().filter(|idle| !**idle).count() as u64;
        let split = split.0.iter().filter(|split| **split).count() as u64;
        SPLITS.with(|counts| {
            let (steps, splits, apart) = counts.get();
            counts.set((
                steps + running,
                splits + split,
                apart + u64::from(split > 0 && split < running),
            ));
        });
    }

    /// A second of `b737-mission` at the 0.1-ms step, leakage, kp and N2 scaled, as the
    /// batch of `tests/ensemble.rs`'s
    /// `lanes_that_split_their_steps_at_different_cusps_equal_their_single_runs`.
    fn member(k: u32) -> ValidScenario {
        let k = f64::from(k);
        let mut s: Scenario = preset("b737-mission").expect("preset exists").scenario;
        s.duration_s = 1.0;
        s.solver.step_s = Some(1e-4);
        s.hydraulics.leakage_coefficient *= 0.8 + 0.15 * k;
        s.controller.pid.kp *= 1.2 - 0.08 * k;
        for point in &mut s.engine.n2_rpm {
            point[1] *= 0.985 + 0.006 * k;
        }
        s.validate().expect("valid")
    }

    #[test]
    fn lanes_split_apart_at_the_tenth_of_a_ms_step() {
        // That batch's lanes do split their steps (about a fifth of them in this first
        // second, at 8500 rpm), and apart: in many steps some lanes split and the others
        // take their whole step (a third of the steps in two lanes, over half in four).
        let scenarios: Vec<ValidScenario> = (0..6).map(member).collect();
        let refs: Vec<&ValidScenario> = scenarios.iter().collect();
        let mut kernels = vec![Kernel::Separate];
        if let Some(fused) = Fused::detect() {
            kernels.push(Kernel::Fused(fused));
        }
        for kernel in kernels {
            SPLITS.set((0, 0, 0));
            let mut observers: Vec<NullObserver> = refs.iter().map(|_| NullObserver).collect();
            for outcome in run_many_fixed_on(kernel, &refs, &mut observers) {
                outcome.expect("runs");
            }
            let (lane_steps, split, apart) = SPLITS.get();
            let name = kernel.name();
            assert_eq!(lane_steps, 6 * 10_000, "{name}");
            let fraction = split as f64 / lane_steps as f64;
            assert!((0.1..0.3).contains(&fraction), "{name}: {fraction} split");
            let vector_steps = lane_steps / lanes_for(kernel) as u64;
            assert!(
                apart as f64 > 0.2 * vector_steps as f64,
                "{name}: {apart} of {vector_steps} steps split apart"
            );
        }
    }
}

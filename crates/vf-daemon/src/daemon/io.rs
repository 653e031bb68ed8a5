//! The IO thread: owns every iceoryx2 port; publishes what the control thread hands
//! it, takes commands and requests through the [`Session`] policy and hands the
//! result to the control thread through latest-value cells.
//!
//! It wakes when the control thread unparks it after a record, and at least every
//! [`IO_POLL`] to take commands and requests (so a command sent just after a state
//! reaches the next cycle).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::ipc::{DaemonPortStats, DaemonPorts};
use crate::rt::{CellWriter, Consumer, Producer, now_ns};
use crate::wire::OperatingStateCode;

use super::control::Published;
use super::session::{CommandOutcome, HandSample, InputSample, Intent, Session};

/// Longest sleep of the IO thread between looks at the command services.
pub const IO_POLL: Duration = Duration::from_micros(200);

/// The ends of the hand-offs the IO thread owns.
pub struct IoPorts {
    /// To the control thread: what the clients want.
    pub intent: CellWriter<Intent>,
    /// To the control thread: the lease holder's newest command.
    pub input: CellWriter<InputSample>,
    /// To the control thread: the simulated hand.
    pub hand: CellWriter<HandSample>,
    /// From the control thread: the records to publish.
    pub records: Consumer<Published>,
    /// To the recorder, when recording: a copy of every record published.
    pub recorder: Option<Producer<Published>>,
    /// To the live Foxglove view, when serving one: a copy of every record published.
    pub live: Option<Producer<Published>>,
}

/// What the IO thread did.
#[derive(Clone, Copy, Debug, Default)]
pub struct IoSummary {
    /// The ports' counters.
    pub ports: DaemonPortStats,
    /// Records published.
    pub published: u64,
    /// Publish calls that failed.
    pub publish_errors: u64,
    /// Leases that ended because their holder fell silent.
    pub leases_expired: u64,
}

/// Runs the IO thread until `stop` is set and `control_done` says the control thread
/// has handed its last record (then publishes what is left and returns).
pub fn run_io(
    mut ports: DaemonPorts,
    mut session: Session,
    io: IoPorts,
    stop: Arc<AtomicBool>,
    control_done: Arc<AtomicBool>,
) -> IoSummary {
    let IoPorts {
        mut intent,
        mut input,
        mut hand,
        mut records,
        mut recorder,
        mut live,
    } = io;
    let mut summary = IoSummary::default();
    let mut last_intent = *session.intent();
    intent.store(last_intent);
    loop {
        let finishing = control_done.load(Ordering::Acquire);
        // 1. Publish every record handed over.
        while let Some(result) = records.pop_with(|r| {
            let state = OperatingStateCode::from_code(r.state.operating_state)
                .unwrap_or(OperatingStateCode::Fault);
            if let Some(rec) = &mut recorder {
                // Never waits: a full recorder ring drops the copy (counted there).
                let _ = rec.push_ref(r);
            }
            if let Some(l) = &mut live {
                // Never waits either: a full live ring drops the copy (counted there).
                let _ = l.push_ref(r);
            }
            (
                ports.publish_state(&r.state, &r.measured, &r.setpoint, &r.pose, &r.operating),
                state,
            )
        }) {
            let (published, state) = result;
            session.observe_operating_state(state);
            match published {
                Ok(()) => summary.published += 1,
                Err(_) => summary.publish_errors += 1,
            }
        }
        if finishing {
            break;
        }
        // 2. Commands, through the lease policy.
        let now = now_ns();
        ports.drain_force(&mut |c| match session.on_force(c, now) {
            CommandOutcome::Accepted(s) | CommandOutcome::RejectedHolder(s) => input.store(s),
            CommandOutcome::Rejected => {}
        });
        ports.drain_velocity(&mut |c| match session.on_velocity(c, now) {
            CommandOutcome::Accepted(s) | CommandOutcome::RejectedHolder(s) => input.store(s),
            CommandOutcome::Rejected => {}
        });
        ports.drain_hand_force(&mut |c| {
            if let Some(h) = session.on_hand_force(c, now) {
                hand.store(h);
            }
        });
        // 3. Requests.
        let _ = ports.poll_requests(&mut |r| session.on_request(r, now));
        // 4. The lease watchdog.
        session.tick(now);
        if *session.intent() != last_intent {
            last_intent = *session.intent();
            intent.store(last_intent);
        }
        if stop.load(Ordering::Acquire) && control_done.load(Ordering::Acquire) {
            continue; // one more pass publishes the last records
        }
        std::thread::park_timeout(IO_POLL);
    }
    summary.ports = ports.stats();
    summary.leases_expired = session.leases_expired();
    summary
}

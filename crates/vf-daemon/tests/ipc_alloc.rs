//! How much iceoryx2 0.10 allocates per call after warm-up, on the daemon's side
//! (publish, receive, serve a request) and on a client's (wait for a state, send a
//! command, a request round trip), with a counting global allocator that counts per
//! thread. The figures are printed (`--nocapture`) and written into the docs of
//! `vf_daemon::ipc`; the assertions hold the steady state to them.
#![allow(unsafe_code)] // a global allocator is an unsafe impl

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::mpsc;
use std::time::Duration;

use vf_daemon::ipc::*;

use common::*;

struct Counting;

thread_local! {
    /// (allocations, bytes) of this thread. Const-initialised and without a
    /// destructor, so the allocator may touch it at any time.
    static COUNTS: Cell<(u64, u64)> = const { Cell::new((0, 0)) };
}

fn count(bytes: usize) {
    let _ = COUNTS.try_with(|c| {
        let (n, b) = c.get();
        c.set((n + 1, b + bytes as u64));
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator, which upholds
// `GlobalAlloc`'s contract; counting touches only a thread-local `Cell`.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: the caller's layout is passed on as given.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size);
        // SAFETY: `ptr` and `layout` come from this allocator (the system's), as the
        // caller guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn counts() -> (u64, u64) {
    COUNTS.with(|c| c.get())
}

/// Allocations and bytes of one kind of call.
#[derive(Clone, Copy, Debug, Default)]
struct Tally {
    calls: u64,
    allocs: u64,
    bytes: u64,
    max_allocs: u64,
}

impl Tally {
    fn add(&mut self, allocs: u64, bytes: u64) {
        self.calls += 1;
        self.allocs += allocs;
        self.bytes += bytes;
        self.max_allocs = self.max_allocs.max(allocs);
    }
    fn line(&self, what: &str) -> String {
        let per = |x: u64| x as f64 / self.calls.max(1) as f64;
        format!(
            "| {what} | {} | {:.2} | {:.1} | {} |",
            self.calls,
            per(self.allocs),
            per(self.bytes),
            self.max_allocs
        )
    }
}

fn measure<R>(warm: bool, tally: &mut Tally, f: impl FnOnce() -> R) -> R {
    let (n0, b0) = counts();
    let r = f();
    let (n1, b1) = counts();
    if warm {
        tally.add(n1 - n0, b1 - b0);
    }
    r
}

const WARM_UP: u64 = 200;
const CYCLES: u64 = 1200;

#[derive(Debug, Default)]
struct DaemonTallies {
    publish: Tally,
    receive_some: Tally,
    receive_none: Tally,
    serve_one: Tally,
    serve_none: Tally,
}

#[test]
fn steady_state_heap_use_per_call() {
    let prefix = unique_prefix("alloc");
    let mut ports = DaemonPorts::open(&prefix, &DaemonOptions::default()).expect("open");
    let (tx, rx) = mpsc::channel();
    let daemon = std::thread::spawn(move || {
        let mut t = DaemonTallies::default();
        let mut policy = Policy::default();
        for seq in 0..CYCLES {
            let warm = seq >= WARM_UP;
            let (s, m, sp, cp, os) = cycle_records(seq, &policy);
            measure(warm, &mut t.publish, || {
                ports.publish_state(&s, &m, &sp, &cp, &os).expect("publish")
            });
            let (n0, b0) = counts();
            let got = ports.receive_force();
            let (n1, b1) = counts();
            if warm {
                match got {
                    Some(_) => t.receive_some.add(n1 - n0, b1 - b0),
                    None => t.receive_none.add(n1 - n0, b1 - b0),
                }
            }
            let (n0, b0) = counts();
            let served = ports
                .poll_requests(&mut |r| policy.handle(r))
                .expect("poll");
            let (n1, b1) = counts();
            if warm {
                match served {
                    0 => t.serve_none.add(n1 - n0, b1 - b0),
                    _ => t.serve_one.add(n1 - n0, b1 - b0),
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        tx.send(t).unwrap();
        ports
    });

    let mut client = Client::attach(
        &prefix,
        ClientOptions {
            attach_timeout: Duration::from_secs(5),
            ..ClientOptions::default()
        },
    )
    .expect("attach");
    let (mut wait, mut latest, mut force, mut ping) = Default::default();
    let mut i = 0u64;
    while i < CYCLES - WARM_UP / 2 {
        let warm = i >= WARM_UP;
        if measure(warm, &mut wait, || {
            client.wait_state(Duration::from_millis(200)).is_err()
        }) {
            break; // the daemon finished
        }
        measure(warm, &mut latest, || client.latest_state().is_some());
        measure(warm, &mut force, || {
            client.send_force([1.0, 0.0, 0.0], [0.0; 3]).expect("force")
        });
        if i.is_multiple_of(4) {
            measure(warm, &mut ping, || client.ping().expect("ping"));
        }
        i += 1;
    }
    let t = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("daemon tallies");
    drop(daemon.join().expect("daemon thread"));

    let table = [
        "| call | calls | allocations per call | bytes per call | most in one call |",
        "|---|---|---|---|---|",
        &t.publish
            .line("DaemonPorts::publish_state (5 records, 1 notify)"),
        &t.receive_some
            .line("DaemonPorts::receive_force, a record waiting"),
        &t.receive_none
            .line("DaemonPorts::receive_force, none waiting"),
        &t.serve_one.line("DaemonPorts::poll_requests, one request"),
        &t.serve_none.line("DaemonPorts::poll_requests, none"),
        &wait.line("Client::wait_state"),
        &latest.line("Client::latest_state"),
        &force.line("Client::send_force"),
        &ping.line("Client::ping (send, wait, response)"),
    ]
    .join("\n");
    eprintln!("{table}");

    assert!(
        t.publish.calls >= 500 && wait.calls >= 300,
        "too few measured calls"
    );
    assert!(t.receive_some.calls > 0 && t.serve_one.calls > 0 && ping.calls > 0);

    // The figures of the docs (iceoryx2 0.10.0): one allocation per loaned sample (its
    // shared state, an `Arc`), nothing per receive, wait or notify. A new iceoryx2 that
    // changes them fails here: measure again and update `vf_daemon::ipc`'s docs.
    let most = |t: &Tally| t.max_allocs;
    assert_eq!(most(&t.publish), 5, "publish_state: one per record");
    assert_eq!(most(&t.receive_some) + most(&t.receive_none), 0, "receive");
    assert_eq!(most(&t.serve_none), 0, "poll_requests with nothing pending");
    assert!(most(&t.serve_one) <= 2, "poll_requests, one request");
    assert_eq!(most(&wait) + most(&latest), 0, "the client's state reads");
    assert!(most(&force) <= 1 && most(&ping) <= 1, "the client's sends");
}

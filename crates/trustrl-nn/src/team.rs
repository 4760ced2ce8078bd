//! A team of persistent worker threads for splitting one update across cores.
//!
//! A [`Team`] of `n` threads is the calling thread plus `n − 1` workers that live as long as the
//! team. [`Team::run`] hands every thread one part of a job and returns when all parts are done;
//! [`Team::join`] runs two closures, one on the caller and one on a worker. Nothing is spawned or
//! allocated per job, so a team can split work as small as one GEMM of an update (tens of
//! microseconds): workers spin briefly for the next job, then sleep until one comes.
//!
//! The engine splits only in ways that do not change a single value: GEMM output tiles are
//! computed by the same kernel in the same order whichever thread computes them, and independent
//! networks do not share a value. So results are bitwise the same for every thread count, which the
//! tests check. A job started from inside a running job (a GEMM inside a joined closure) runs its
//! parts one after another on its own thread instead of waiting for a busy team.

use crate::gemm::GemmScratch;
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a waiting thread spins before it yields its core to other runnable threads on each
/// check.
const SPIN: Duration = Duration::from_micros(50);
/// How long an idle worker stays awake (spinning, then yielding) before it sleeps. Waking a
/// sleeping thread costs microseconds on bare metal but up to milliseconds on a virtual machine
/// whose idle vCPU the host has descheduled, so a worker stays awake through the gaps between the
/// updates of a training loop (environment steps, a rollout) and sleeps only when training pauses.
const AWAKE: Duration = Duration::from_millis(3);

/// Waits while `busy()` holds: spins, then yields, then (when `sleep` is given, after [`AWAKE`])
/// returns `false` so that the caller can sleep; `true` once `busy()` is false.
fn wait_while(busy: impl Fn() -> bool, can_sleep: bool) -> bool {
    let start = Instant::now();
    let mut n = 0u32;
    while busy() {
        n = n.wrapping_add(1);
        if !n.is_multiple_of(64) {
            std::hint::spin_loop();
            continue;
        }
        let waited = start.elapsed();
        if can_sleep && waited >= AWAKE {
            return false;
        }
        if waited >= SPIN {
            std::thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
    true
}

type Job = *const (dyn Fn(usize) + Sync);

struct State {
    /// Bumped once per job; workers wait for it to change.
    epoch: AtomicU64,
    /// The current job, valid while `pending > 0` (see [`Team::run`]).
    job: UnsafeCell<Option<Job>>,
    /// Worker parts of the current job not yet finished.
    pending: AtomicUsize,
    /// Whether a worker's part panicked.
    panicked: AtomicBool,
    stop: AtomicBool,
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
    /// One GEMM scratch per thread (index 0 is the caller's), for split products.
    pub(crate) scratch: Vec<Mutex<GemmScratch<f32>>>,
}

// SAFETY: `job` is written only by the thread that holds `busy` in `run`, while no worker reads it
// (before the epoch bump, after `pending` reached 0); workers read it only between those points.
unsafe impl Sync for State {}
unsafe impl Send for State {}

/// A pointer shared by the threads of one split pass, each touching its own elements.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shared<P>(pub(crate) P);
// SAFETY: the threads of a split pass touch disjoint elements, and the pass ends (`Team::run`
// returns) before the memory is used otherwise.
unsafe impl<P> Sync for Shared<P> {}
unsafe impl<P> Send for Shared<P> {}

impl<P: Copy> Shared<P> {
    // A method, so that closures capture the whole (Sync) wrapper, not its raw field.
    pub(crate) fn get(&self) -> P {
        self.0
    }
}

/// Persistent threads that share one update's work (see the module docs).
pub struct Team {
    shared: Arc<State>,
    busy: AtomicBool,
    workers: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Team").field("threads", &self.threads()).finish()
    }
}

impl Team {
    /// A team of `threads` threads (the caller included; 0 is taken as 1). Spawns `threads − 1`
    /// workers; fails only if the OS refuses a thread.
    pub fn new(threads: usize) -> std::io::Result<Arc<Team>> {
        let threads = threads.max(1);
        let shared = Arc::new(State {
            epoch: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            pending: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            scratch: (0..threads).map(|_| Mutex::new(GemmScratch::default())).collect(),
        });
        let mut workers = Vec::with_capacity(threads - 1);
        for part in 1..threads {
            let sh = shared.clone();
            workers.push(
                std::thread::Builder::new().name(format!("trustrl-team-{part}")).spawn(move || worker(&sh, part))?,
            );
        }
        Ok(Arc::new(Team { shared, busy: AtomicBool::new(false), workers }))
    }

    /// Threads of the team, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `f(0)`, …, `f(threads − 1)`, part 0 on the calling thread and each other part on its
    /// worker, and returns when all are done. From inside a running job (or on a one-thread team)
    /// the parts run one after another here. Panics if a part panicked.
    pub fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        let n = self.threads();
        if n == 1 || self.busy.swap(true, Ordering::Acquire) {
            (0..n).for_each(f);
            return;
        }
        let sh = &*self.shared;
        // SAFETY: we hold `busy` and no job is pending, so no worker reads `job` now. The pointer's
        // lifetime is erased: it is cleared below, after every worker has finished with it.
        unsafe {
            let erased: Job = std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), Job>(f as *const _);
            *sh.job.get() = Some(erased);
        }
        sh.pending.store(n - 1, Ordering::SeqCst);
        sh.epoch.fetch_add(1, Ordering::SeqCst);
        if sh.sleepers.load(Ordering::SeqCst) > 0 {
            let _g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
            sh.wake.notify_all();
        }
        let mine = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(0)));
        wait_while(|| sh.pending.load(Ordering::Acquire) > 0, false);
        // SAFETY: every worker has finished its part (pending is 0).
        unsafe { *sh.job.get() = None };
        let theirs = sh.panicked.swap(false, Ordering::SeqCst);
        self.busy.store(false, Ordering::Release);
        if let Err(p) = mine {
            std::panic::resume_unwind(p);
        }
        assert!(!theirs, "a worker of the team panicked");
    }

    /// Runs `a` here and `b` on a worker (both here, one after the other, on a one-thread team or
    /// inside a running job) and returns both results.
    pub fn join<A, B, RA, RB>(&self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        B: FnOnce() -> RB + Send,
        RA: Send,
        RB: Send,
    {
        let (a, b) = (Mutex::new(Some(a)), Mutex::new(Some(b)));
        let (ra, rb) = (Mutex::new(None), Mutex::new(None));
        let run_a = || {
            if let Some(a) = a.lock().unwrap_or_else(|e| e.into_inner()).take() {
                *ra.lock().unwrap_or_else(|e| e.into_inner()) = Some(a());
            }
        };
        let run_b = || {
            if let Some(b) = b.lock().unwrap_or_else(|e| e.into_inner()).take() {
                *rb.lock().unwrap_or_else(|e| e.into_inner()) = Some(b());
            }
        };
        self.run(&|part| match part {
            0 => run_a(),
            1 => run_b(),
            _ => {}
        });
        // A one-thread team only ran part 0.
        run_b();
        let ra = ra.into_inner().unwrap_or_else(|e| e.into_inner()).expect("part 0 ran");
        let rb = rb.into_inner().unwrap_or_else(|e| e.into_inner()).expect("part 1 ran");
        (ra, rb)
    }

    /// The GEMM scratch of part `part`.
    pub(crate) fn scratch(&self, part: usize) -> std::sync::MutexGuard<'_, GemmScratch<f32>> {
        self.shared.scratch[part].lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Runs `a` and `b` side by side on `team` (one after the other, here, without one) and returns
/// both results.
pub fn join<A, B, RA, RB>(team: Option<&Team>, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    match team {
        Some(t) => t.join(a, b),
        None => (a(), b()),
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        let sh = &*self.shared;
        sh.stop.store(true, Ordering::SeqCst);
        sh.epoch.fetch_add(1, Ordering::SeqCst);
        {
            let _g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
            sh.wake.notify_all();
        }
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

fn worker(sh: &State, part: usize) {
    let mut seen = 0u64;
    loop {
        // Wait for the next epoch: spin, yield, then sleep.
        if !wait_while(|| sh.epoch.load(Ordering::Acquire) == seen, true) {
            let mut g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
            sh.sleepers.fetch_add(1, Ordering::SeqCst);
            while sh.epoch.load(Ordering::SeqCst) == seen {
                g = sh.wake.wait(g).unwrap_or_else(|e| e.into_inner());
            }
            sh.sleepers.fetch_sub(1, Ordering::SeqCst);
        }
        seen = sh.epoch.load(Ordering::Acquire);
        if sh.stop.load(Ordering::SeqCst) {
            return;
        }
        // SAFETY: the job is set before the epoch bump and cleared only after `pending` is 0,
        // which needs this part's decrement below.
        let job = unsafe { *sh.job.get() };
        if let Some(job) = job {
            // SAFETY: the caller of `run` keeps the closure alive until `pending` is 0.
            let f = unsafe { &*job };
            if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(part))).is_err() {
                sh.panicked.store(true, Ordering::SeqCst);
            }
        }
        sh.pending.fetch_sub(1, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_part_runs_once_per_job_and_join_returns_both() {
        for threads in 1..=3 {
            let team = Team::new(threads).unwrap();
            let hits: Vec<AtomicUsize> = (0..threads).map(|_| AtomicUsize::new(0)).collect();
            for _ in 0..1000 {
                team.run(&|p| {
                    hits[p].fetch_add(1, Ordering::Relaxed);
                });
            }
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1000), "{threads} threads");
            let (mut x, mut y) = (0, 0);
            let (a, b) = team.join(
                || {
                    x += 1;
                    7
                },
                || {
                    y += 2;
                    "b"
                },
            );
            assert_eq!((a, b, x, y), (7, "b", 1, 2));
        }
    }

    #[test]
    fn a_nested_job_runs_inline_instead_of_deadlocking() {
        let team = Team::new(2).unwrap();
        let n = AtomicUsize::new(0);
        team.run(&|_| {
            team.run(&|_| {
                n.fetch_add(1, Ordering::Relaxed);
            })
        });
        assert_eq!(n.load(Ordering::Relaxed), 4);
    }

    #[test]
    fn a_panicking_part_panics_the_caller_and_the_team_stays_usable() {
        let team = Team::new(2).unwrap();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            team.run(&|p| assert!(p != 1, "part 1 fails"));
        }));
        assert!(r.is_err());
        let n = AtomicUsize::new(0);
        team.run(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn a_sleeping_worker_wakes_for_the_next_job() {
        let team = Team::new(2).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let n = AtomicUsize::new(0);
        team.run(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 2);
    }
}

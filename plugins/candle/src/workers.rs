//! The fast path's threads: helpers that run the parts of one parallel step
//! beside the calling thread, and nothing else.
//!
//! Why not rayon: a job sent into rayon's pool from outside it goes through
//! its global injector, which allocates a block every 63 jobs (a frame is 21
//! steps), and its idle workers spin for a while before they sleep, on the
//! cores the control loop and the camera share. Here a step is published
//! under a mutex and the helpers are woken by a condition variable (futexes
//! on Linux: no allocation), after a short spin that catches the next step
//! of the same frame.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a helper spins for the next step before it sleeps: a frame's
/// steps follow each other within microseconds.
const SPIN: Duration = Duration::from_micros(50);

/// One step's work: part `i` of `parts`, borrowed for the step only.
#[derive(Clone, Copy)]
struct Job {
    work: *const (dyn Fn(usize) + Sync),
}

// SAFETY: `work` is `Sync` and outlives the step: `Workers::run` returns
// only once every helper has finished its part.
unsafe impl Send for Job {}

struct State {
    job: Option<Job>,
    /// Helpers still running the current step.
    running: usize,
    /// Helpers asleep on `wake` (the caller wakes them only then: a
    /// notification is a system call).
    sleeping: usize,
    quit: bool,
}

struct Shared {
    state: Mutex<State>,
    /// Bumped (under the lock) when a step is published.
    step: AtomicU64,
    /// Helpers still in the step's work: what the caller spins on before
    /// it sleeps (`State::running`, under the lock, is what it trusts).
    busy: AtomicUsize,
    wake: Condvar,
    finished: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A helper that panicked poisons nothing we cannot go on from.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The calling thread and `helpers` threads, running the parts of a step.
pub struct Workers {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl Workers {
    /// One part per core: the caller and a helper per other core.
    pub fn per_core() -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::new(cores.saturating_sub(1))
    }

    /// The caller and `helpers` threads. A helper that cannot be started
    /// leaves fewer parts, never an error.
    pub fn new(helpers: usize) -> Self {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                job: None,
                running: 0,
                sleeping: 0,
                quit: false,
            }),
            step: AtomicU64::new(0),
            busy: AtomicUsize::new(0),
            wake: Condvar::new(),
            finished: Condvar::new(),
        });
        let threads = (1..=helpers)
            .map_while(|part| {
                let shared = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("exohal-fast-{part}"))
                    .spawn(move || helper(&shared, part))
                    .ok()
            })
            .collect();
        Self { shared, threads }
    }

    /// Parts a step is cut into: the caller's and each helper's.
    pub fn parts(&self) -> usize {
        self.threads.len() + 1
    }

    /// Runs `work(part)` for every part at once, the caller doing part 0;
    /// returns when all are done. `work` must not call `run` itself.
    pub fn run(&self, work: &(dyn Fn(usize) + Sync)) {
        if self.threads.is_empty() {
            work(0);
            return;
        }
        // SAFETY (the lifetime cast): the helpers drop the job before
        // `running` reaches zero, and this function waits for that.
        let job = Job {
            work: unsafe {
                std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static (dyn Fn(usize) + Sync)>(
                    work,
                )
            },
        };
        let sleeping = {
            let mut state = self.shared.lock();
            state.job = Some(job);
            state.running = self.threads.len();
            self.shared
                .busy
                .store(self.threads.len(), Ordering::Relaxed);
            self.shared.step.fetch_add(1, Ordering::Release);
            state.sleeping
        };
        if sleeping > 0 {
            self.shared.wake.notify_all();
        }
        // The caller's part; a panic here must still wait for the helpers
        // before `work` goes out of scope.
        let caller = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(0)));
        // Spin while a helper finishes its last item (waking from the
        // condition variable costs tens of microseconds on a VM, and a
        // frame has 21 steps), then sleep.
        let spin_until = Instant::now() + SPIN;
        while self.shared.busy.load(Ordering::Acquire) > 0 && Instant::now() < spin_until {
            std::hint::spin_loop();
        }
        let mut state = self.shared.lock();
        while state.running > 0 {
            state = self
                .shared
                .finished
                .wait(state)
                .unwrap_or_else(|e| e.into_inner());
        }
        state.job = None;
        drop(state);
        if let Err(panic) = caller {
            std::panic::resume_unwind(panic);
        }
    }
}

impl Workers {
    /// Runs `work(part, item)` for every item of `0..items`, each once,
    /// the parts taking the next item as they finish the last: a part
    /// whose thread the machine holds up leaves its items to the others.
    pub fn run_items(&self, items: usize, work: &(dyn Fn(usize, usize) + Sync)) {
        let next = std::sync::atomic::AtomicUsize::new(0);
        self.run(&|part| {
            loop {
                let item = next.fetch_add(1, Ordering::Relaxed);
                if item >= items {
                    break;
                }
                work(part, item);
            }
        });
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        self.shared.lock().quit = true;
        self.shared.step.fetch_add(1, Ordering::Release);
        self.shared.wake.notify_all();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn helper(shared: &Shared, part: usize) {
    let mut seen = 0u64;
    loop {
        // Spin briefly for the next step, then sleep until it comes.
        let spin_until = Instant::now() + SPIN;
        while shared.step.load(Ordering::Acquire) == seen && Instant::now() < spin_until {
            std::hint::spin_loop();
        }
        let job = {
            let mut state = shared.lock();
            while shared.step.load(Ordering::Acquire) == seen && !state.quit {
                state.sleeping += 1;
                state = shared.wake.wait(state).unwrap_or_else(|e| e.into_inner());
                state.sleeping -= 1;
            }
            if state.quit {
                return;
            }
            seen = shared.step.load(Ordering::Acquire);
            state.job
        };
        if let Some(job) = job {
            // SAFETY: the step's caller keeps `work` alive until this
            // helper has counted itself out below.
            let work = unsafe { &*job.work };
            // A panicking part is this part's loss; the step still ends.
            let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(part)));
        }
        shared.busy.fetch_sub(1, Ordering::Release);
        let mut state = shared.lock();
        state.running -= 1;
        if state.running == 0 {
            shared.finished.notify_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn every_part_runs_once_per_step_on_its_own_thread() {
        let workers = Workers::new(3);
        assert_eq!(workers.parts(), 4);
        for step in 0..200usize {
            let hits: Vec<AtomicUsize> = (0..4).map(|_| AtomicUsize::new(0)).collect();
            let names = Mutex::new(Vec::new());
            workers.run(&|part| {
                hits[part].fetch_add(step + 1, Ordering::Relaxed);
                names
                    .lock()
                    .unwrap()
                    .push(std::thread::current().name().map(str::to_string));
            });
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == step + 1));
            let mut names = names.into_inner().unwrap();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), 4, "four parts on four threads");
        }
    }

    #[test]
    fn every_item_runs_once() {
        let workers = Workers::new(2);
        for items in [0usize, 1, 7, 100] {
            let hits: Vec<AtomicUsize> = (0..items).map(|_| AtomicUsize::new(0)).collect();
            workers.run_items(items, &|part, item| {
                assert!(part < 3);
                hits[item].fetch_add(1, Ordering::Relaxed);
            });
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
        }
    }

    #[test]
    fn no_helpers_runs_on_the_caller_and_a_sleeping_pool_wakes() {
        let alone = Workers::new(0);
        let ran = AtomicUsize::new(0);
        alone.run(&|part| {
            assert_eq!(part, 0);
            ran.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(ran.load(Ordering::Relaxed), 1);
        let workers = Workers::new(1);
        std::thread::sleep(Duration::from_millis(20));
        workers.run(&|_| {
            ran.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(ran.load(Ordering::Relaxed), 3);
    }

    #[test]
    fn a_panicking_caller_part_waits_for_the_helpers_then_unwinds() {
        let workers = Workers::new(1);
        let helper_done = AtomicUsize::new(0);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            workers.run(&|part| {
                if part == 0 {
                    panic!("part 0");
                }
                std::thread::sleep(Duration::from_millis(10));
                helper_done.fetch_add(1, Ordering::Relaxed);
            })
        }));
        assert!(r.is_err());
        assert_eq!(helper_done.load(Ordering::Relaxed), 1);
        // And the pool still works.
        workers.run(&|_| {});
    }
}

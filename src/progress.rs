//! Progress of long work, told without printing: core numerics call `tell(what, done, total)`
//! as they go (the optimal solve per iteration, …); whoever runs them — the script layer, for a
//! campaign — installs a sink for the current thread with `install`, and the guard it returns
//! removes it again. With no sink, telling is one thread-local read.
//!
//! Loops that run inside many kinds of work (the simulation kernels: a play, a model's fit, but
//! also every product of a CG solve) tell through `step` instead, which says something only
//! inside `labelled` work: a play is labelled, a CG product is not, so a solve shows its
//! iterations and not thousands of simulations. Labelled work that ends within a second says
//! nothing (a short play would only add lines to the run's log).
//!
//! News that a person wants as it happens — one line per iteration of the drive loop, a step
//! back of its guard — goes the same way through `note`, to the sink `install_notes` installs.

use std::cell::{Cell, RefCell};
use std::rc::Rc;

/// Where progress goes: `(what, done, total)`.
pub type Sink = Rc<dyn Fn(&str, usize, usize)>;

/// Where notes go: `(what, text)`.
pub type NoteSink = Rc<dyn Fn(&str, &str)>;

thread_local! {
    static NOTES: RefCell<Option<NoteSink>> = const { RefCell::new(None) };
    static SINK: RefCell<Option<Sink>> = const { RefCell::new(None) };
    static LABEL: Cell<Option<Label>> = const { Cell::new(None) };
}

/// Labelled work: its name, when it began, and whether a step was told.
#[derive(Clone, Copy)]
struct Label {
    what: &'static str,
    since: std::time::Instant,
    told: bool,
}

/// How long labelled work runs before its steps are told.
const QUIET: std::time::Duration = std::time::Duration::from_secs(1);

/// Runs `f` with the loops inside it telling their `step`s as `what`.
pub fn labelled<T>(what: &'static str, f: impl FnOnce() -> T) -> T {
    struct Back(Option<Label>);
    impl Drop for Back {
        fn drop(&mut self) {
            LABEL.with(|l| l.set(self.0));
        }
    }
    let label = Label {
        what,
        since: std::time::Instant::now(),
        told: false,
    };
    let _back = Back(LABEL.with(|l| l.replace(Some(label))));
    f()
}

/// A long loop advanced to `done` of `total`: told as the work it runs in, when that work is
/// `labelled` and has run a second (its end then too); nothing otherwise.
pub fn step(done: usize, total: usize) {
    let Some(mut label) = LABEL.with(|l| l.get()) else {
        return;
    };
    let end = done >= total;
    if (end && label.told) || (!end && label.since.elapsed() >= QUIET) {
        label.told = !end;
        LABEL.with(|l| l.set(Some(label)));
        tell(label.what, done, total);
    }
}

/// Puts the sink it replaced back when dropped.
pub struct Installed {
    previous: Option<Sink>,
}

impl Drop for Installed {
    fn drop(&mut self) {
        let previous = self.previous.take();
        SINK.with(|s| *s.borrow_mut() = previous);
    }
}

/// Sends this thread's progress to `sink` until the returned guard is dropped.
#[must_use = "progress goes to the sink only while the guard lives"]
pub fn install(sink: Sink) -> Installed {
    let previous = SINK.with(|s| s.borrow_mut().replace(sink));
    Installed { previous }
}

/// Puts the note sink it replaced back when dropped.
pub struct InstalledNotes {
    previous: Option<NoteSink>,
}

impl Drop for InstalledNotes {
    fn drop(&mut self) {
        let previous = self.previous.take();
        NOTES.with(|s| *s.borrow_mut() = previous);
    }
}

/// Sends this thread's notes to `sink` until the returned guard is dropped.
#[must_use = "notes go to the sink only while the guard lives"]
pub fn install_notes(sink: NoteSink) -> InstalledNotes {
    let previous = NOTES.with(|s| s.borrow_mut().replace(sink));
    InstalledNotes { previous }
}

/// A line of news from `what` (e.g. "iterate"), for whoever listens; nothing without a sink.
pub fn note(what: &str, text: &str) {
    let sink = NOTES.with(|s| s.borrow().clone());
    if let Some(f) = sink {
        f(what, text);
    }
}

/// Whether anyone listens to notes (so that a note is not formatted for nobody).
pub fn noted() -> bool {
    NOTES.with(|s| s.borrow().is_some())
}

/// Long work advanced: `done` of `total` steps of `what`.
pub fn tell(what: &str, done: usize, total: usize) {
    // the sink is cloned out first, so that it may itself tell (or install) without a borrow
    // conflict
    let sink = SINK.with(|s| s.borrow().clone());
    if let Some(f) = sink {
        f(what, done, total);
    }
}

/// Tells, once a second and from the first second on, how long a wait for a rig has lasted
/// against what the play should take: `what` with the seconds waited of the drive's duration
/// (the rig answering later than that shows as done = total). `last` keeps the second last told.
pub fn waited(what: &str, since: std::time::Instant, expected_s: f64, last: &mut u64) {
    let s = since.elapsed().as_secs();
    if s >= 1 && s > *last {
        *last = s;
        let total = expected_s.ceil().max(1.0) as usize;
        tell(what, (s as usize).min(total), total);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_reaches_the_installed_sink_only_while_its_guard_lives() {
        let seen = Rc::new(RefCell::new(Vec::new()));
        tell("before", 0, 1);
        {
            let s = seen.clone();
            let _g = install(Rc::new(move |w: &str, d, t| {
                s.borrow_mut().push((w.to_string(), d, t))
            }));
            tell("solve", 1, 4);
            {
                let _inner = install(Rc::new(|_: &str, _, _| {}));
                tell("hidden", 2, 4);
            }
            tell("solve", 4, 4);
        }
        tell("after", 1, 1);
        assert_eq!(
            *seen.borrow(),
            vec![("solve".to_string(), 1, 4), ("solve".to_string(), 4, 4)]
        );
    }

    #[test]
    fn a_wait_for_a_rig_is_told_once_a_second_against_the_drive() {
        let seen = Rc::new(RefCell::new(Vec::new()));
        let s = seen.clone();
        let _g = install(Rc::new(move |w: &str, d, t| {
            s.borrow_mut().push((w.to_string(), d, t))
        }));
        let mut last = 0;
        let now = std::time::Instant::now();
        // the first second says nothing
        waited("play", now, 2.5, &mut last);
        let Some(then) = now.checked_sub(std::time::Duration::from_millis(2500)) else {
            return;
        };
        waited("play", then, 2.5, &mut last);
        waited("play", then, 2.5, &mut last);
        // longer than the drive: done, not beyond
        let Some(late) = now.checked_sub(std::time::Duration::from_secs(9)) else {
            return;
        };
        waited("play", late, 2.5, &mut last);
        assert_eq!(
            *seen.borrow(),
            vec![("play".to_string(), 2, 3), ("play".to_string(), 3, 3)]
        );
    }

    #[test]
    fn steps_are_told_only_inside_labelled_work_and_as_it() {
        let seen = Rc::new(RefCell::new(Vec::new()));
        let s = seen.clone();
        let _g = install(Rc::new(move |w: &str, d, t| {
            s.borrow_mut().push((w.to_string(), d, t))
        }));
        step(1, 2);
        // quick work says nothing
        labelled("quick", || {
            step(1, 2);
            step(2, 2)
        });
        let v = labelled("rig play", || {
            std::thread::sleep(QUIET);
            step(1, 2);
            labelled("inner", || step(1, 3));
            step(2, 2);
            7
        });
        step(2, 2);
        assert_eq!(v, 7);
        assert_eq!(
            *seen.borrow(),
            vec![
                ("rig play".to_string(), 1, 2),
                ("rig play".to_string(), 2, 2)
            ]
        );
    }
}

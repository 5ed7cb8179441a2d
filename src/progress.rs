//! Progress of long work, told without printing: core numerics call `tell(what, done, total)`
//! as they go (the optimal solve per iteration, …); whoever runs them — the script layer, for a
//! campaign — installs a sink for the current thread with `install`, and the guard it returns
//! removes it again. With no sink, telling is one thread-local read.

use std::cell::RefCell;
use std::rc::Rc;

/// Where progress goes: `(what, done, total)`.
pub type Sink = Rc<dyn Fn(&str, usize, usize)>;

thread_local! {
    static SINK: RefCell<Option<Sink>> = const { RefCell::new(None) };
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

/// Long work advanced: `done` of `total` steps of `what`.
pub fn tell(what: &str, done: usize, total: usize) {
    // the sink is cloned out first, so that it may itself tell (or install) without a borrow
    // conflict
    let sink = SINK.with(|s| s.borrow().clone());
    if let Some(f) = sink {
        f(what, done, total);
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
}

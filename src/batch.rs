//! Offline batch runs: one member stepped to its end into a [`Record`] of
//! the ride signals, and ensembles of members run in parallel (rayon).
//!
//! An ensemble is reproducible for a given member list whatever the number
//! of threads: every member is a deterministic function of its own inputs
//! and the results come back in the list's order. Nothing here opens a file
//! or reads a clock; a member's CSV goes to a writer its caller owns.

use rayon::prelude::*;

use crate::analysis::channels::COLUMNS;
use crate::model::{Fault, Simulator, TickOutputs};
use crate::record::Record;

/// Why a batch run failed.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("{origin}: {fault}")]
    Fault { origin: String, fault: Fault },
    #[error("{origin}: writing its rows: {source}")]
    Write { origin: String, source: std::io::Error },
    #[error("starting {threads} worker threads: {source}")]
    Pool { threads: usize, source: rayon::ThreadPoolBuildError },
}

/// Steps `sim` for `ticks` ticks and keeps [`COLUMNS`]; every tick's
/// outputs also go to `on_row` (a CSV writer, say). `origin` names the run
/// in the record and in errors.
pub fn ride_record(
    sim: &mut Simulator,
    ticks: u64,
    origin: &str,
    on_row: &mut dyn FnMut(&TickOutputs) -> std::io::Result<()>,
) -> Result<Record, BatchError> {
    let n = ticks as usize;
    let mut t_s = Vec::with_capacity(n);
    let mut cols: Vec<Vec<f64>> = vec![Vec::with_capacity(n); COLUMNS.len()];
    for _ in 0..ticks {
        let o = sim.step_tick().map_err(|fault| BatchError::Fault { origin: origin.into(), fault })?;
        on_row(&o).map_err(|source| BatchError::Write { origin: origin.into(), source })?;
        t_s.push(o.t_s);
        for (c, v) in cols.iter_mut().zip(crate::analysis::channels::values(&o)) {
            c.push(v);
        }
    }
    Ok(Record {
        origin: origin.into(),
        fs_hz: 1.0 / sim.dt_tick_s(),
        t_s,
        columns: COLUMNS.iter().map(|s| s.to_string()).zip(cols).collect(),
    })
}

/// Runs `member` on every item on `jobs` threads (0: one per core) and
/// returns the results in the items' order.
pub fn par_members<I: Sync, T: Send, E: Send>(
    items: &[I],
    jobs: usize,
    member: impl Fn(&I) -> Result<T, E> + Sync + Send,
) -> Result<Vec<Result<T, E>>, BatchError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("member-{i}"))
        .build()
        .map_err(|source| BatchError::Pool { threads: jobs, source })?;
    Ok(pool.install(|| items.par_iter().map(member).collect()))
}

/// The terrain seeds of an ensemble of `n` members from `first`:
/// `first, first + 1, …` (wrapping at `u64::MAX`).
pub fn seeds(first: u64, n: usize) -> Vec<u64> {
    (0..n as u64).map(|k| first.wrapping_add(k)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::rig;
    use crate::model::{Model, MountKind, Terrain};

    fn sim(seed: u64) -> Simulator {
        let (p, _, sc) = rig::embedded("travel").unwrap();
        let model = Model::new(p, &sc, MountKind::Rubber, Terrain::synthetic(&sc.terrain, seed).unwrap());
        Simulator::new(model, sc.dt_tick_s, sc.substeps).unwrap()
    }

    #[test]
    fn an_ensemble_is_the_same_whatever_the_thread_count() {
        let run =
            |jobs| par_members(&seeds(3, 4), jobs, |&s| ride_record(&mut sim(s), 300, "m", &mut |_| Ok(()))).unwrap();
        let (one, three) = (run(1), run(3));
        for (a, b) in one.iter().zip(&three) {
            assert_eq!(a.as_ref().unwrap(), b.as_ref().unwrap());
        }
        let (a, b) = (one[0].as_ref().unwrap(), one[1].as_ref().unwrap());
        assert_ne!(a.columns, b.columns, "seeds 3 and 4 give different runs");
    }

    #[test]
    fn a_member_keeps_every_tick_of_the_ride_signals() {
        let mut rows = 0;
        let r = ride_record(&mut sim(1), 250, "m", &mut |_| {
            rows += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!((rows, r.t_s.len(), r.columns.len(), r.fs_hz), (250, 250, 7, 1000.0));
        assert_eq!(r.t_s[0], 0.0);
    }

    #[test]
    fn a_failing_writer_names_the_member() {
        let e = ride_record(&mut sim(1), 10, "travel/rubber seed 1", &mut |_| Err(std::io::Error::other("disk full")))
            .unwrap_err();
        assert_eq!(e.to_string(), "travel/rubber seed 1: writing its rows: disk full");
    }

    #[test]
    fn seeds_count_up_from_the_first() {
        assert_eq!(seeds(7, 3), vec![7, 8, 9]);
        assert_eq!(seeds(u64::MAX, 2), vec![u64::MAX, 0]);
    }
}

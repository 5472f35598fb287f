//! The commands that launch a run's processes (`run`, `stress`), the thin commands each child process
//! is (`roles`), and what they share: the scenario's overrides from flags, the checks of what a run
//! needs, the hosts of a run, and the assembly of its summary.

pub mod computer;
pub mod hosts;
pub mod keys;
pub mod needs;
pub mod overrides;
pub mod roles;
pub mod run;
pub mod stress;
pub mod summary;

//! The command line's own modules: its arguments, one module per subcommand, the glue between a
//! run and the HDF5 recorder, and stopping a run on a signal.

pub mod args;
pub mod bench;
pub mod check;
pub mod output;
pub mod run;
pub mod stop;
pub mod study;
pub mod sweep;

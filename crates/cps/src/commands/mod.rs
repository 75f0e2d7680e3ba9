//! The file-facing subcommands of the `cps` program: `import`, `calibrate`, `segment` and
//! `edges`. Each module holds its clap arguments and its `run` function; the JSON they write
//! is documented in `docs/outputs.md`.

pub mod calibrate;
pub mod edges;
pub mod import;
pub mod segment;

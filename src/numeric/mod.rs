//! From symbolic expressions to fast numeric code: a flat tape (SSA instructions, shared
//! subexpressions computed once, no allocation and no tree walking when evaluated).

pub mod basis;
mod bvp;
pub(crate) mod dense;
pub mod direct;
pub mod flat;
mod tape;

pub use bvp::CompiledBvp;
pub use direct::Transcription;
pub use tape::{LANES, LaneScratch, Lanes, Split, Tape, TapeError};

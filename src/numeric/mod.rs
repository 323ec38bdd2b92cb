//! From symbolic expressions to fast numeric code: a flat tape (SSA instructions, shared
//! subexpressions computed once, no allocation and no tree walking when evaluated).

mod tape;

pub use tape::{Tape, TapeError};

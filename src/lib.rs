pub mod diagnostic;
pub mod symbolic;
pub mod syntax;

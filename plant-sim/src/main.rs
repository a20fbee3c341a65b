//! tdcim-plant-sim binary.
fn main() {}

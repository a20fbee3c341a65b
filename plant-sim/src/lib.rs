//! Plant models and the offline simulator.

//! Shared-memory ABI between tdcimd, tdcim-plant-sim and tdcim-client.

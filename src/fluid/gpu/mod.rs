//! The wgpu fluid backend. Not built yet: asking for it is answered with a clear error.

use super::FluidError;

/// The error every request for the GPU backend gets until it is built.
pub fn unavailable() -> FluidError {
    FluidError::NoAdapter(
        "the GPU backend is not built yet in this version; use --backend cpu".into(),
    )
}

//! Integration tests of both render backends.
//!
//! wgpu tests need a Vulkan adapter (lavapipe: `apt-get install -y mesa-vulkan-drivers`). Without
//! one they print a note and skip, unless `SOCNAV_REQUIRE_GPU_ADAPTER=1` (CI), where a missing
//! adapter fails them.

mod agreement;
mod common;
mod depth_mask;
mod golden;
mod readback;
mod sensor_api;
mod video;

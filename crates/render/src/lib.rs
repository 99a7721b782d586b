//! Offscreen batch renderer (wgpu, headless; CPU ray-cast backend) producing RGB8, z-depth and person masks; implements task's sensor trait

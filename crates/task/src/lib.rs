//! The SocialNav task: episodes, kinematics with sliding, reward, termination, vectorised
//! environments, metrics, trajectory logs and scripted agents.
//!
//! Must not know: wgpu (images arrive through [`sensor::Sensor`]) or candle.

pub mod sensor;

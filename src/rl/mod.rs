//! Reinforcement learning: a hand-written Q-network (MLP 12-32-32-32-32-4, Adam), experience
//! replay, double DQN on the canonical scenario of the mirror simulator, model files, the
//! learning-curve CSV and SVG plot, and training as a job ([`train::train_to_files`]). The policies built on the networks are in
//! [`crate::policy::rl`].

pub mod dqn;
pub mod features;
pub mod mlp;
pub mod model;
pub mod plot;
pub mod replay;
pub mod train;

//! Reinforcement learning: action distributions ([`distributions`]), discounted returns
//! ([`returns`]) and proximal policy optimisation ([`ppo`]), written against burn so any
//! aviary network with log-probabilities and a value head can be trained by it (PVN2's
//! Stage 2 in SuReAL, and the toy task the tests learn).

pub mod distributions;
pub mod ppo;
pub mod returns;

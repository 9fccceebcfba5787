//! aviary's learners. This crate grows the models and training loops (ResNet8, U-Net, PVN2,
//! SuReAL); it starts with the thesis's output encoding, which the models and the datasets
//! share.

pub mod bins;

//! The integration tests of `rig-solve`, one binary (each test file is a module).

mod classical_ball;
mod cnn_accuracy;
mod cnn_ball;
mod cnn_contract;
mod cnn_flips;
mod cnn_native;
mod cnn_v2;
mod diligent_objects;
mod inspect_sim;
mod integrate_ball;
mod nearfield_sim;
mod preprocess_fixture;
mod support;

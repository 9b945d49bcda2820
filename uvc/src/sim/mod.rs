//! A simulated D435.
pub mod d435_descriptors;

pub mod bag;
pub mod images;

//! Output to the robot's motion controller: the versioned wire protocol
//! ([`protocol`], specified in `src/output/PROTOCOL.md`), the TCP / Unix-socket server that
//! fans results out to several clients without letting any of them stall the pipeline
//! ([`server`]), and a client ([`client`]).

pub mod client;
pub mod protocol;
pub mod server;
pub mod sink;

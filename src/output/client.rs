//! A client of the result server: what `brickseg client` uses, and a reference for the motion
//! controller's own implementation.

use std::io::{self, Read, Write};
use std::net::TcpStream;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use thiserror::Error;

use super::protocol::{
    MAX_SERVER_BODY, Message, ProtocolError, SERVER_MAGIC, decode_message, encode_client, message_len,
};
use super::server::Endpoint;

/// Why receiving failed.
#[derive(Debug, Error)]
pub enum ClientError {
    #[error("connection")]
    Io(#[from] io::Error),
    #[error("the server sent a bad message: {0}")]
    Protocol(#[from] ProtocolError),
    #[error("the server closed the connection")]
    Closed,
    /// Nothing arrived within the read timeout ([`ResultClient::set_read_timeout`]).
    #[error("no message from the server in {:.1} s (is it running and sending results?)", .0.as_secs_f64())]
    Timeout(Duration),
}

enum Stream {
    Tcp(TcpStream),
    Unix(UnixStream),
}

/// A connection to the result server.
pub struct ResultClient {
    stream: Stream,
    timeout: Option<Duration>,
    buf: Vec<u8>,
    /// The raw bytes of the last message received (for recording).
    last_raw: Vec<u8>,
}

impl ResultClient {
    /// Connects and subscribes with `options` (e.g. [`super::protocol::SUB_CONFIDENCE`]).
    pub fn connect(endpoint: &Endpoint, options: u32) -> Result<Self, ClientError> {
        let stream = match endpoint {
            Endpoint::Tcp(addr) => {
                let s = TcpStream::connect(addr)?;
                s.set_nodelay(true)?;
                Stream::Tcp(s)
            }
            Endpoint::Unix(path) => Stream::Unix(UnixStream::connect(path)?),
        };
        let mut client = ResultClient { stream, timeout: None, buf: Vec::new(), last_raw: Vec::new() };
        client.send(&Message::Subscribe { options })?;
        Ok(client)
    }

    /// Makes [`ResultClient::next_message`] fail with [`ClientError::Timeout`] when no byte
    /// arrives for `timeout` (`None`: wait forever, the default).
    pub fn set_read_timeout(&mut self, timeout: Option<Duration>) -> Result<(), ClientError> {
        match &self.stream {
            Stream::Tcp(s) => s.set_read_timeout(timeout)?,
            Stream::Unix(s) => s.set_read_timeout(timeout)?,
        }
        self.timeout = timeout;
        Ok(())
    }

    /// Sends a client message (subscribe or ping).
    pub fn send(&mut self, msg: &Message) -> Result<(), ClientError> {
        let mut out = Vec::new();
        encode_client(&mut out, msg);
        match &mut self.stream {
            Stream::Tcp(s) => s.write_all(&out)?,
            Stream::Unix(s) => s.write_all(&out)?,
        }
        Ok(())
    }

    /// Sends raw bytes: for tests of how the server treats a misbehaving client.
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), ClientError> {
        match &mut self.stream {
            Stream::Tcp(s) => s.write_all(bytes)?,
            Stream::Unix(s) => s.write_all(bytes)?,
        }
        Ok(())
    }

    /// The raw bytes of the message last returned by [`ResultClient::next_message`].
    pub fn last_raw(&self) -> &[u8] {
        &self.last_raw
    }

    /// Blocks for the next message.
    pub fn next_message(&mut self) -> Result<Message, ClientError> {
        let mut chunk = [0u8; 64 * 1024];
        loop {
            if let Some(len) = message_len(&self.buf, SERVER_MAGIC, MAX_SERVER_BODY)?
                && self.buf.len() >= len
            {
                let msg = decode_message(&self.buf[..len], SERVER_MAGIC, MAX_SERVER_BODY)?;
                self.last_raw.clear();
                self.last_raw.extend_from_slice(&self.buf[..len]);
                self.buf.drain(..len);
                return Ok(msg);
            }
            let read = match &mut self.stream {
                Stream::Tcp(s) => s.read(&mut chunk),
                Stream::Unix(s) => s.read(&mut chunk),
            };
            let n = match (read, self.timeout) {
                (Ok(n), _) => n,
                // A socket read timeout shows as WouldBlock on Unix, TimedOut elsewhere.
                (Err(e), Some(t))
                    if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) =>
                {
                    return Err(ClientError::Timeout(t));
                }
                (Err(e), _) if e.kind() == io::ErrorKind::Interrupted => continue,
                (Err(e), _) => return Err(e.into()),
            };
            if n == 0 {
                return Err(ClientError::Closed);
            }
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }
}

//! A bare socket that speaks the protocol frame by frame, to play a misbehaving or scripted
//! peer of either side.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use alc_bridge::Key;
use alc_bridge::frame::{self, FRAGMENTS_PER_BLOCK, Frame, Message};
use alc_plant::SampleBlock;

/// How long a scripted peer waits for any one frame before the test fails.
pub const PATIENCE: Duration = Duration::from_secs(10);

pub struct Raw {
    pub socket: UdpSocket,
    seq: u32,
    pub session_id: u64,
    /// The replay counter of the next frame sent.
    pub counter: u64,
    /// The key frames are sealed and read with (the all-zero key unless a test sets one).
    pub key: Key,
}

impl Raw {
    pub fn bind() -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        Raw {
            socket,
            seq: 0,
            session_id: 0,
            counter: 1,
            key: Key::default(),
        }
    }

    pub fn addr(&self) -> SocketAddr {
        self.socket.local_addr().unwrap()
    }

    pub fn send(&mut self, to: SocketAddr, message: Message) {
        let bytes = self.frame(message);
        self.socket.send_to(&bytes, to).unwrap();
    }

    /// The datagram of `message` from this peer.
    pub fn frame(&mut self, message: Message) -> Vec<u8> {
        let mut frame = Frame::new(self.session_id, self.seq, message);
        frame.counter = self.counter;
        self.seq += 1;
        self.counter += 1;
        frame::encode_keyed(&frame, &self.key)
    }

    /// The next frame that decodes, with its sender.
    pub fn recv(&self) -> (Frame, SocketAddr) {
        let deadline = Instant::now() + PATIENCE;
        let mut buf = [0u8; 2048];
        while Instant::now() < deadline {
            if let Ok((len, from)) = self.socket.recv_from(&mut buf)
                && let Ok(frame) = frame::decode_keyed(&buf[..len], &self.key)
            {
                return (frame, from);
            }
        }
        panic!("no frame within {PATIENCE:?}");
    }

    /// The next frame for which `pick` gives a value, skipping the others.
    pub fn recv_where<T>(&self, mut pick: impl FnMut(&Frame) -> Option<T>) -> T {
        let deadline = Instant::now() + PATIENCE;
        while Instant::now() < deadline {
            let (frame, _) = self.recv();
            if let Some(v) = pick(&frame) {
                return v;
            }
        }
        panic!("no such frame within {PATIENCE:?}");
    }

    /// The fragments of the next whole block, reassembled (other frames are skipped).
    pub fn recv_block(&self) -> SampleBlock {
        let mut parts: Vec<Option<Vec<u8>>> = vec![None; FRAGMENTS_PER_BLOCK];
        let mut seq = None;
        while parts.iter().any(Option::is_none) {
            let f = self.recv_where(|f| match &f.message {
                Message::SampleBlock(b) => Some(b.clone()),
                _ => None,
            });
            if seq.is_some_and(|s| s != f.block_seq) {
                panic!("fragments of blocks {seq:?} and {} mixed", f.block_seq);
            }
            seq = Some(f.block_seq);
            parts[usize::from(f.index)] = Some(f.data);
        }
        let bytes: Vec<u8> = parts.into_iter().flatten().flatten().collect();
        frame::decode_block(&bytes).unwrap()
    }
}

/// Polls `cond` until it holds, failing the test after [`PATIENCE`].
pub fn eventually(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + PATIENCE;
    while !cond() {
        assert!(Instant::now() < deadline, "{what}: not within {PATIENCE:?}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

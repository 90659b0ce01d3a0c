//! The CAN transport drivers talk to, and an in-process bus behind it.
//!
//! [`CanTransport`] is what a driver needs of a bus: send a frame without
//! blocking, receive the next one with a timeout. The socketcan and slcan
//! transports implement it on real systems; [`InProcessBus`] implements it
//! here, for tests and wire-level emulators, with the faults a real bus
//! shows: frames lost, delayed or corrupted, and bus-off.
//!
//! Semantics follow socketcan's defaults: a frame sent on one endpoint
//! reaches every other endpoint, not its sender; a receive queue that
//! overflows drops the newest frame (counted), as a full socket buffer does.

use crate::transport::can::CanFrame;
use exohal_core::{DeviceError, ErrorKind};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// A CAN bus as a driver sees it.
pub trait CanTransport: Send {
    /// The bus's name (`can0`, `/dev/ttyACM0`), for messages.
    fn name(&self) -> &str;
    /// Queues `frame` for sending. Never blocks: a full transmit queue is an
    /// error (socketcan's ENOBUFS), and so is a bus that is off.
    fn send(&mut self, frame: &CanFrame) -> Result<(), DeviceError>;
    /// The next frame received, waiting at most `timeout`; `None` when none
    /// came. A bus that went off is an error here too, so that a driver's
    /// receiving thread notices it without sending.
    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, DeviceError>;
    /// Another handle on the same node (the same socket, adapter or bus
    /// endpoint), so that one thread may receive while another sends: a
    /// frame sent on either reaches neither, as with one socket. Only one
    /// handle should receive.
    fn try_clone(&self) -> Result<Box<dyn CanTransport>, DeviceError>;
    /// Leaves the bus in order (an slcan adapter closes its channel);
    /// dropping the handle closes it too, less politely.
    fn close(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

/// Faults of an [`InProcessBus`], each drawn per frame sent.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BusFaults {
    /// Probability that a frame reaches nobody.
    pub drop: f64,
    /// Probability that one data bit of a frame is flipped for everybody
    /// (a frame with data only).
    pub corrupt: f64,
    /// How late every frame arrives.
    pub delay: Duration,
}

/// Frames one endpoint's receive queue holds before it drops new ones.
pub const RECEIVE_QUEUE: usize = 1024;

struct Node {
    queue: VecDeque<(Instant, CanFrame)>,
    overflowed: u64,
    open: bool,
}

struct State {
    nodes: Vec<Node>,
    faults: BusFaults,
    bus_off: bool,
    rng: u64,
    sent: u64,
    lost: u64,
}

struct Shared {
    name: String,
    state: Mutex<State>,
    arrived: Condvar,
}

/// A CAN bus inside the process.
#[derive(Clone)]
pub struct InProcessBus {
    shared: Arc<Shared>,
}

/// What an [`InProcessBus`] carried.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames sent.
    pub sent: u64,
    /// Frames the drop fault lost.
    pub lost: u64,
    /// Frames dropped by full receive queues, over all endpoints.
    pub overflowed: u64,
}

impl InProcessBus {
    /// A bus called `name`, fault-free; `seed` draws its faults.
    pub fn new(name: &str, seed: u64) -> Self {
        Self {
            shared: Arc::new(Shared {
                name: name.to_string(),
                state: Mutex::new(State {
                    nodes: Vec::new(),
                    faults: BusFaults::default(),
                    bus_off: false,
                    rng: seed | 1,
                    sent: 0,
                    lost: 0,
                }),
                arrived: Condvar::new(),
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.shared
            .state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// A new node on the bus.
    pub fn endpoint(&self) -> BusEndpoint {
        let mut state = self.lock();
        state.nodes.push(Node {
            queue: VecDeque::new(),
            overflowed: 0,
            open: true,
        });
        BusEndpoint {
            node: Arc::new(NodeHandle {
                shared: self.shared.clone(),
                node: state.nodes.len() - 1,
            }),
        }
    }

    /// Sets the faults from now on.
    pub fn set_faults(&self, faults: BusFaults) {
        self.lock().faults = faults;
    }

    /// Takes the bus off (every send fails) or brings it back.
    pub fn set_bus_off(&self, off: bool) {
        self.lock().bus_off = off;
        self.shared.arrived.notify_all();
    }

    /// What the bus carried so far.
    pub fn stats(&self) -> BusStats {
        let state = self.lock();
        BusStats {
            sent: state.sent,
            lost: state.lost,
            overflowed: state.nodes.iter().map(|n| n.overflowed).sum(),
        }
    }
}

/// One node's access to an [`InProcessBus`]; clones
/// ([`CanTransport::try_clone`]) share the node, which leaves the bus when
/// the last of them is dropped.
pub struct BusEndpoint {
    node: Arc<NodeHandle>,
}

struct NodeHandle {
    shared: Arc<Shared>,
    node: usize,
}

impl NodeHandle {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.shared
            .state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn bus_off_error(&self) -> DeviceError {
        DeviceError::new(
            ErrorKind::Disconnected,
            format!(
                "{}: bus-off: the controller stopped after too many errors",
                self.shared.name
            ),
        )
    }
}

impl Drop for NodeHandle {
    fn drop(&mut self) {
        let mut state = self.lock();
        let node = &mut state.nodes[self.node];
        node.open = false;
        node.queue.clear();
    }
}

/// xorshift64: a uniform draw in [0, 1).
fn draw(rng: &mut u64) -> f64 {
    *rng ^= *rng << 13;
    *rng ^= *rng >> 7;
    *rng ^= *rng << 17;
    (*rng >> 11) as f64 / (1u64 << 53) as f64
}

impl CanTransport for BusEndpoint {
    fn name(&self) -> &str {
        &self.node.shared.name
    }

    fn try_clone(&self) -> Result<Box<dyn CanTransport>, DeviceError> {
        Ok(Box::new(BusEndpoint {
            node: self.node.clone(),
        }))
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), DeviceError> {
        let this = &*self.node;
        let mut guard = this.lock();
        let state = &mut *guard;
        if state.bus_off {
            return Err(this.bus_off_error());
        }
        state.sent += 1;
        let faults = state.faults;
        if faults.drop > 0.0 && draw(&mut state.rng) < faults.drop {
            state.lost += 1;
            return Ok(());
        }
        let mut frame = *frame;
        if faults.corrupt > 0.0 && !frame.data().is_empty() && draw(&mut state.rng) < faults.corrupt
        {
            let bits = frame.data().len() * 8;
            let bit = ((draw(&mut state.rng) * bits as f64) as usize).min(bits - 1);
            let mut data = frame.data().to_vec();
            data[bit / 8] ^= 1 << (bit % 8);
            frame = CanFrame::new(frame.id(), frame.is_extended(), &data).unwrap_or(frame);
        }
        let at = Instant::now() + faults.delay;
        for (i, node) in state.nodes.iter_mut().enumerate() {
            if i == this.node || !node.open {
                continue;
            }
            if node.queue.len() >= RECEIVE_QUEUE {
                node.overflowed += 1;
            } else {
                node.queue.push_back((at, frame));
            }
        }
        drop(guard);
        this.shared.arrived.notify_all();
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, DeviceError> {
        let this = &*self.node;
        let deadline = Instant::now() + timeout;
        let mut state = this.lock();
        loop {
            if state.bus_off {
                return Err(this.bus_off_error());
            }
            let now = Instant::now();
            let head = state.nodes[this.node].queue.front().map(|(at, _)| *at);
            match head {
                Some(at) if at <= now => {
                    return Ok(state.nodes[this.node].queue.pop_front().map(|(_, f)| f));
                }
                _ if now >= deadline => return Ok(None),
                Some(at) => {
                    let wait = at.min(deadline) - now;
                    state = this
                        .shared
                        .arrived
                        .wait_timeout(state, wait)
                        .map(|(s, _)| s)
                        .unwrap_or_else(|p| p.into_inner().0);
                }
                None => {
                    state = this
                        .shared
                        .arrived
                        .wait_timeout(state, deadline - now)
                        .map(|(s, _)| s)
                        .unwrap_or_else(|p| p.into_inner().0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(id, true, data).unwrap()
    }

    #[test]
    fn a_frame_reaches_every_other_node_and_not_its_sender() {
        let bus = InProcessBus::new("test0", 1);
        let (mut a, mut b, mut c) = (bus.endpoint(), bus.endpoint(), bus.endpoint());
        a.send(&frame(0x2901, &[1, 2, 3])).unwrap();
        let short = Duration::from_millis(50);
        assert_eq!(b.recv(short).unwrap(), Some(frame(0x2901, &[1, 2, 3])));
        assert_eq!(c.recv(short).unwrap(), Some(frame(0x2901, &[1, 2, 3])));
        assert_eq!(
            a.recv(Duration::from_millis(5)).unwrap(),
            None,
            "no echo to the sender"
        );
        assert_eq!(bus.stats().sent, 1);
    }

    #[test]
    fn a_receiver_waits_for_a_frame_sent_from_another_thread() {
        let bus = InProcessBus::new("test0", 1);
        let mut rx = bus.endpoint();
        let mut tx = bus.endpoint();
        let sender = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            tx.send(&frame(5, &[9])).unwrap();
        });
        let started = Instant::now();
        assert_eq!(
            rx.recv(Duration::from_secs(2)).unwrap(),
            Some(frame(5, &[9]))
        );
        assert!(started.elapsed() >= Duration::from_millis(15));
        sender.join().unwrap();
    }

    #[test]
    fn faults_lose_delay_and_corrupt_frames() {
        let bus = InProcessBus::new("test0", 7);
        let (mut tx, mut rx) = (bus.endpoint(), bus.endpoint());
        bus.set_faults(BusFaults {
            drop: 1.0,
            ..Default::default()
        });
        tx.send(&frame(1, &[0])).unwrap();
        assert_eq!(rx.recv(Duration::from_millis(10)).unwrap(), None);
        assert_eq!(bus.stats().lost, 1);

        bus.set_faults(BusFaults {
            corrupt: 1.0,
            ..Default::default()
        });
        tx.send(&frame(1, &[0; 8])).unwrap();
        let got = rx.recv(Duration::from_millis(10)).unwrap().unwrap();
        let flipped: u32 = got.data().iter().map(|b| b.count_ones()).sum();
        assert_eq!(flipped, 1, "one bit flipped: {got:?}");

        bus.set_faults(BusFaults {
            delay: Duration::from_millis(30),
            ..Default::default()
        });
        let sent = Instant::now();
        tx.send(&frame(1, &[1])).unwrap();
        assert_eq!(rx.recv(Duration::from_millis(10)).unwrap(), None, "not yet");
        assert!(rx.recv(Duration::from_secs(1)).unwrap().is_some());
        assert!(sent.elapsed() >= Duration::from_millis(30));
    }

    #[test]
    fn bus_off_fails_sends_naming_the_bus() {
        let bus = InProcessBus::new("test0", 1);
        let mut tx = bus.endpoint();
        bus.set_bus_off(true);
        let e = tx.send(&frame(1, &[])).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Disconnected);
        assert!(
            e.message.contains("test0") && e.message.contains("bus-off"),
            "{e}"
        );
        let mut rx = bus.endpoint();
        assert_eq!(
            rx.recv(Duration::from_millis(5)).unwrap_err().kind,
            ErrorKind::Disconnected,
            "a receiver learns of it too"
        );
        bus.set_bus_off(false);
        assert!(tx.send(&frame(1, &[])).is_ok());
    }

    #[test]
    fn clones_share_their_node_and_it_leaves_the_bus_with_the_last() {
        let bus = InProcessBus::new("test0", 1);
        let mut a = bus.endpoint();
        let mut a2 = a.try_clone().unwrap();
        let mut b = bus.endpoint();
        a2.send(&frame(7, &[1])).unwrap();
        assert_eq!(
            a.recv(Duration::from_millis(5)).unwrap(),
            None,
            "a clone's frame is the node's own"
        );
        assert_eq!(
            b.recv(Duration::from_millis(50)).unwrap(),
            Some(frame(7, &[1]))
        );
        b.send(&frame(8, &[2])).unwrap();
        assert_eq!(
            a2.recv(Duration::from_millis(50)).unwrap(),
            Some(frame(8, &[2]))
        );
        drop(a);
        b.send(&frame(9, &[])).unwrap();
        assert_eq!(
            a2.recv(Duration::from_millis(50)).unwrap(),
            Some(frame(9, &[])),
            "still on the bus while a clone lives"
        );
    }

    #[test]
    fn a_full_receive_queue_drops_new_frames_and_counts_them() {
        let bus = InProcessBus::new("test0", 1);
        let (mut tx, mut rx) = (bus.endpoint(), bus.endpoint());
        for i in 0..RECEIVE_QUEUE as u32 + 10 {
            tx.send(&frame(i, &[])).unwrap();
        }
        assert_eq!(bus.stats().overflowed, 10);
        assert_eq!(
            rx.recv(Duration::ZERO).unwrap().map(|f| f.id()),
            Some(0),
            "the oldest stays"
        );
    }
}

//! One writer for all subscribers: publishing a notification walks the topic's
//! subscribers in the publisher's own thread and writes the shared line to each socket with one
//! non-blocking `try_write`, so a scan's notification costs no wake-up of another thread (the
//! pipeline thread publishes `scan` and `stations`, the monitor `status`). Only a subscriber whose
//! socket does not take the whole line falls back to its own connection task, which writes the
//! queued rest (and every later line) with the waiting write of [`crate::connection`].
//!
//! Each connection has one [`Outlet`]: its write half and, behind one short mutex, its backlog.
//! Everything written to the socket goes through it, so lines never interleave: a publisher
//! writes only while the backlog is empty and nobody else is writing (`busy` false), and
//! queues otherwise. The mutex is held for non-blocking work only (a `try_write`, queue
//! operations), never across an `.await`, so a publisher never waits for a client: a full
//! socket costs it one `EAGAIN`, and a client that does not read loses its oldest
//! notifications (at most `api.subscriber_queue` per topic stay queued), counted and told with
//! a `lost` notification by its connection task.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use std::sync::{Arc, Mutex};

use bytes::Bytes;
use dock_api::method::subscribe::{TOPICS, Topic};
use tokio::sync::Notify;

use crate::stream::WriteHalf;
use crate::util::lock;

/// Index of a topic in the per-topic arrays.
pub fn index(t: Topic) -> usize {
    match t {
        Topic::Scans => 0,
        Topic::Stations => 1,
        Topic::Status => 2,
        Topic::Beams => 3,
    }
}

/// A line waiting for the connection task.
#[derive(Debug)]
struct Queued {
    /// The topic of a whole notification not yet started, which may be dropped when the topic
    /// is over its queue; `None` for an answer or the rest of a partly written line, which are
    /// never dropped.
    topic: Option<Topic>,
    line: Bytes,
}

/// An outlet's state behind its mutex.
#[derive(Debug)]
struct Backlog {
    /// Topics whose notifications the connection takes.
    subscribed: [bool; TOPICS],
    /// The connection task owns the socket: it has lines to write or is writing them. While
    /// set, the fan-out only queues.
    busy: bool,
    /// Lines for the connection task, oldest first; a partly written line is first.
    queue: VecDeque<Queued>,
    /// Notifications of each topic in `queue`.
    queued: [usize; TOPICS],
    /// Notifications of each topic dropped since the connection task last took the count.
    lost: [u64; TOPICS],
}

/// What [`Outlet::take`] found besides the lines.
#[derive(Debug, Default)]
pub struct Taken {
    lost: [u64; TOPICS],
}

impl Taken {
    /// Notifications of each topic lost since the last take (none of those with 0), to be
    /// told in `lost` notifications.
    pub fn lost(&self) -> impl Iterator<Item = (Topic, u64)> + '_ {
        Topic::ALL
            .into_iter()
            .map(|t| (t, self.lost[index(t)]))
            .filter(|(_, n)| *n > 0)
    }
}

/// One connection's writing side, shared by its task and the fan-out.
#[derive(Debug)]
pub struct Outlet {
    writer: WriteHalf,
    state: Mutex<Backlog>,
    /// Notifications of one topic kept queued at most (`api.subscriber_queue`).
    cap: usize,
    /// Woken when the fan-out left lines (or a loss) for the connection task.
    pub wake: Notify,
}

impl Outlet {
    /// The outlet of a connection's write half; `cap` is `api.subscriber_queue`.
    pub fn new(writer: WriteHalf, cap: usize) -> Arc<Self> {
        Arc::new(Outlet {
            writer,
            state: Mutex::new(Backlog {
                subscribed: [false; TOPICS],
                busy: false,
                queue: VecDeque::new(),
                queued: [0; TOPICS],
                lost: [0; TOPICS],
            }),
            cap: cap.max(1),
            wake: Notify::new(),
        })
    }

    /// The write half, for the connection task's waiting writes (only while it owns the socket,
    /// i.e. after [`Outlet::take`] gave it lines).
    pub fn writer(&self) -> &WriteHalf {
        &self.writer
    }

    /// Starts or stops taking notifications of `t`. Stopping forgets those still queued and the
    /// losses not yet told, as dropping a queue of them did before.
    pub fn set_subscribed(&self, t: Topic, on: bool) {
        let i = index(t);
        let mut b = lock(&self.state);
        b.subscribed[i] = on;
        if !on {
            b.queue.retain(|q| q.topic != Some(t));
            b.queued[i] = 0;
            b.lost[i] = 0;
        }
    }

    /// The fan-out's write of one notification: straight to the socket when it is free and
    /// takes the whole line, queued for the connection task otherwise. Never waits.
    fn offer(&self, t: Topic, line: &Bytes) {
        let i = index(t);
        let mut b = lock(&self.state);
        if !b.subscribed[i] {
            return;
        }
        if b.busy {
            self.push_notification(&mut b, t, line.clone());
            return;
        }
        match self.writer.try_write(line) {
            Ok(n) if n == line.len() => return,
            // Started: the rest must follow before anything else.
            Ok(n) => b.queue.push_back(Queued {
                topic: None,
                line: line.slice(n..),
            }),
            // A full socket, or a failed one: the connection task's own write finds the
            // error again and ends the connection.
            Err(_) => self.push_notification(&mut b, t, line.clone()),
        }
        b.busy = true;
        drop(b);
        self.wake.notify_one();
    }

    /// Queues a notification behind the connection task's lines, dropping the topic's oldest
    /// queued one beyond the cap (counted in `lost`).
    fn push_notification(&self, b: &mut Backlog, t: Topic, line: Bytes) {
        let i = index(t);
        if b.queued[i] >= self.cap
            && let Some(at) = b.queue.iter().position(|q| q.topic == Some(t))
        {
            b.queue.remove(at);
            b.queued[i] -= 1;
            b.lost[i] += 1;
        }
        b.queue.push_back(Queued {
            topic: Some(t),
            line,
        });
        b.queued[i] += 1;
    }

    /// The connection task's write of an answer: straight to the socket when it is free (true
    /// once it took the whole line); otherwise queued, and the caller must
    /// [`take`](Outlet::take) and write what is queued.
    pub fn answer(&self, line: Bytes) -> bool {
        let mut b = lock(&self.state);
        if !b.busy {
            match self.writer.try_write(&line) {
                Ok(n) if n == line.len() => return true,
                Ok(n) => b.queue.push_back(Queued {
                    topic: None,
                    line: line.slice(n..),
                }),
                Err(_) => b.queue.push_back(Queued { topic: None, line }),
            }
            b.busy = true;
            return false;
        }
        b.queue.push_back(Queued { topic: None, line });
        false
    }

    /// Moves up to `max` queued lines into `batch` for the connection task to write, with the
    /// losses to tell; `None` when nothing is left, which hands the socket back to the
    /// fan-out.
    pub fn take(&self, batch: &mut Vec<Bytes>, max: usize) -> Option<Taken> {
        let mut b = lock(&self.state);
        if b.queue.is_empty() && b.lost == [0; TOPICS] {
            b.busy = false;
            return None;
        }
        b.busy = true;
        while batch.len() < max {
            let Some(q) = b.queue.pop_front() else { break };
            if let Some(t) = q.topic {
                b.queued[index(t)] -= 1;
            }
            batch.push(q.line);
        }
        Some(Taken {
            lost: std::mem::take(&mut b.lost),
        })
    }
}

/// A notification topic: the subscribers a publisher writes to.
#[derive(Debug, Default)]
pub struct TopicChannel {
    /// Copied on change, so that a publisher takes the list with one `Arc` clone and walks it
    /// without a lock.
    subscribers: Mutex<Arc<Vec<Arc<Outlet>>>>,
    count: AtomicUsize,
}

impl TopicChannel {
    /// Subscribers now, so that a publisher serializes only when someone listens.
    pub fn receiver_count(&self) -> usize {
        self.count.load(Relaxed)
    }

    /// Publishes a line of topic `t` to its subscribers: written to each free socket here, in
    /// the caller's thread, queued for the others' connection tasks; never waits. The snapshot
    /// of the subscribers is dropped at the end, so a connection that ended is not kept open by
    /// it.
    pub fn publish(&self, t: Topic, line: &Bytes) {
        for o in self.snapshot().iter() {
            o.offer(t, line);
        }
    }

    /// Adds a subscriber (once).
    pub fn add(&self, o: &Arc<Outlet>) {
        let mut list = lock(&self.subscribers);
        if list.iter().any(|x| Arc::ptr_eq(x, o)) {
            return;
        }
        let mut next = Vec::with_capacity(list.len() + 1);
        next.extend(list.iter().cloned());
        next.push(o.clone());
        self.count.store(next.len(), Relaxed);
        *list = Arc::new(next);
    }

    /// Removes a subscriber, if it is one.
    pub fn remove(&self, o: &Arc<Outlet>) {
        let mut list = lock(&self.subscribers);
        if !list.iter().any(|x| Arc::ptr_eq(x, o)) {
            return;
        }
        let next: Vec<Arc<Outlet>> = list
            .iter()
            .filter(|x| !Arc::ptr_eq(x, o))
            .cloned()
            .collect();
        self.count.store(next.len(), Relaxed);
        *list = Arc::new(next);
    }

    fn snapshot(&self) -> Arc<Vec<Arc<Outlet>>> {
        lock(&self.subscribers).clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncReadExt;
    use tokio::net::{TcpListener, TcpStream};

    /// A loopback connection: the daemon's write half and the client's stream.
    async fn pair() -> (WriteHalf, TcpStream) {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let client = TcpStream::connect(listener.local_addr().unwrap())
            .await
            .unwrap();
        let (server, _) = listener.accept().await.unwrap();
        (WriteHalf::Tcp(server.into_split().1), client)
    }

    #[tokio::test]
    async fn a_free_socket_takes_the_line_from_the_fan_out_directly() {
        let (w, mut client) = pair().await;
        let o = Outlet::new(w, 4);
        let line = Bytes::from_static(b"{\"method\":\"scan\"}\n");
        o.offer(Topic::Scans, &line);
        o.set_subscribed(Topic::Scans, true);
        o.offer(Topic::Scans, &line);
        assert!(!lock(&o.state).busy);
        let mut got = vec![0; line.len()];
        client.read_exact(&mut got).await.unwrap();
        assert_eq!(got, line, "one line, the unsubscribed offer not written");
    }

    #[tokio::test]
    async fn a_full_socket_queues_keeps_the_newest_and_counts_the_dropped() {
        const CAP: usize = 3;
        let (w, _client) = pair().await;
        let o = Outlet::new(w, CAP);
        o.set_subscribed(Topic::Scans, true);
        o.set_subscribed(Topic::Status, true);
        let line = Bytes::from(vec![b'x'; 64 * 1024]);
        // The client never reads: within a few MB the socket is full.
        let mut offered = 0;
        while !lock(&o.state).busy && offered < 10_000 {
            o.offer(Topic::Scans, &line);
            offered += 1;
        }
        let before = lock(&o.state).queued[0];
        assert!(lock(&o.state).busy && before <= 1, "queued {before}");
        const MORE: usize = 10;
        for k in 0..MORE {
            let numbered = Bytes::from(format!("{k}\n"));
            o.offer(Topic::Scans, &numbered);
        }
        o.offer(Topic::Status, &Bytes::from_static(b"s\n"));
        assert!(!o.answer(Bytes::from_static(b"answer\n")), "queued behind");
        let dropped = (before + MORE - CAP) as u64;
        let mut batch = Vec::new();
        let taken = o.take(&mut batch, 16).unwrap();
        assert_eq!(taken.lost().collect::<Vec<_>>(), [(Topic::Scans, dropped)]);
        let tail: Vec<&[u8]> = batch
            .iter()
            .rev()
            .take(CAP + 2)
            .rev()
            .map(|b| &b[..])
            .collect();
        let newest: Vec<Vec<u8>> = (MORE - CAP..MORE)
            .map(|k| format!("{k}\n").into_bytes())
            .collect();
        assert_eq!(
            tail[..CAP],
            newest.iter().map(|v| &v[..]).collect::<Vec<_>>()[..]
        );
        assert_eq!(tail[CAP..], [&b"s\n"[..], &b"answer\n"[..]]);
        // Unsubscribing forgets what is queued of the topic; an empty outlet is handed back.
        batch.clear();
        o.offer(Topic::Scans, &line);
        o.set_subscribed(Topic::Scans, false);
        assert!(o.take(&mut batch, 16).is_none() && batch.is_empty());
        assert!(!lock(&o.state).busy);
    }
}

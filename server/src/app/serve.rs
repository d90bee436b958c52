//! The accept loop: HTTP/1.1 with keep-alive, each connection bounded in time (its request
//! heads, its idle waits, its request bodies) and their number bounded below the open-file
//! limit, so that slow or idle clients cannot take the descriptors `/healthz` needs.

use std::convert::Infallible;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::Router;
use axum::body::Body;
use axum::extract::ConnectInfo;
use hyper::body::Incoming;
use hyper_util::rt::TokioIo;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, watch};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tower::ServiceExt;
use tower_http::timeout::TimeoutBody;

use crate::config::ServeConfig;

/// Descriptors kept for the database, static files and the rest when the connection cap
/// is derived from the open-file limit.
const RESERVED_DESCRIPTORS: u64 = 256;
/// The default cap's ceiling, whatever the open-file limit.
const MOST_DEFAULT_CONNECTIONS: u64 = 65_536;

#[derive(Debug, Clone, Copy)]
pub struct ConnectionLimits {
    pub header_timeout: Duration,
    pub idle_timeout: Duration,
    pub body_timeout: Duration,
    pub max_connections: usize,
}

impl ConnectionLimits {
    /// The limits `config` asks for; without `--max-connections`, the cap follows the
    /// open-file limit `open_files`.
    pub fn new(config: &ServeConfig, open_files: u64) -> ConnectionLimits {
        let derived = open_files
            .saturating_sub(RESERVED_DESCRIPTORS)
            .clamp(1, MOST_DEFAULT_CONNECTIONS);
        ConnectionLimits {
            header_timeout: Duration::from_secs(config.header_timeout_s),
            idle_timeout: Duration::from_secs(config.idle_timeout_s),
            body_timeout: Duration::from_secs(config.body_timeout_s),
            max_connections: usize::try_from(config.max_connections.unwrap_or(derived))
                .unwrap_or(usize::MAX),
        }
    }
}

/// Raises the soft open-file limit to the hard one and returns the soft limit then in
/// force (the default connection cap is derived from it).
pub fn raise_open_file_limit() -> u64 {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit and setrlimit only read and write the struct passed.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) != 0 {
            tracing::warn!(error = %io::Error::last_os_error(), "cannot read the open-file limit");
            return 1024;
        }
        if limit.rlim_cur < limit.rlim_max {
            let raised = libc::rlimit {
                rlim_cur: limit.rlim_max,
                rlim_max: limit.rlim_max,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &raised) == 0 {
                limit = raised;
            } else {
                tracing::warn!(error = %io::Error::last_os_error(), "cannot raise the open-file limit");
            }
        }
    }
    limit.rlim_cur
}

/// Serves `router` on `listener` until `shutdown` is cancelled, then lets open requests
/// finish (SSE streams end on the same token) and returns.
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: ConnectionLimits,
    shutdown: CancellationToken,
) {
    let open = Arc::new(Semaphore::new(limits.max_connections));
    let connections = TaskTracker::new();
    loop {
        // At the cap, a new connection waits in the listen queue until one closes.
        let permit = tokio::select! {
            permit = Arc::clone(&open).acquire_owned() => permit.expect("the semaphore is never closed"),
            () = shutdown.cancelled() => break,
        };
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(error) => {
                    // Out of descriptors or a connection reset before it was accepted:
                    // pause rather than spin.
                    tracing::warn!(%error, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = shutdown.cancelled() => break,
        };
        let router = router.clone();
        let shutdown = shutdown.clone();
        connections.spawn(async move {
            serve_connection(stream, peer, router, limits, shutdown).await;
            drop(permit);
        });
    }
    connections.close();
    connections.wait().await;
}

/// Where a connection is between requests; the deadline that applies follows from it.
#[derive(Debug, Clone, Copy)]
enum Phase {
    /// Waiting for a request head to begin, since `since`; `kept_alive` once a response
    /// has gone out on this connection.
    Waiting { since: Instant, kept_alive: bool },
    /// A request head has begun arriving at `since`.
    Head { since: Instant },
    /// Requests being handled or answered (a streamed response included).
    Busy(usize),
}

impl Phase {
    fn deadline(self, limits: &ConnectionLimits) -> Option<Instant> {
        match self {
            Phase::Waiting {
                since,
                kept_alive: true,
            } => Some(since + limits.idle_timeout),
            Phase::Waiting {
                since,
                kept_alive: false,
            }
            | Phase::Head { since } => Some(since + limits.header_timeout),
            Phase::Busy(_) => None,
        }
    }
}

async fn serve_connection(
    stream: TcpStream,
    peer: SocketAddr,
    router: Router,
    limits: ConnectionLimits,
    shutdown: CancellationToken,
) {
    let (phase, watched) = watch::channel(Phase::Waiting {
        since: Instant::now(),
        kept_alive: false,
    });
    let phase = Arc::new(phase);
    let io = TokioIo::new(Watched {
        stream,
        phase: Arc::clone(&phase),
    });
    let service = hyper::service::service_fn(move |request: hyper::Request<Incoming>| {
        let busy = Busy::begin(Arc::clone(&phase));
        let mut request =
            request.map(|body| Body::new(TimeoutBody::new(limits.body_timeout, body)));
        request.extensions_mut().insert(ConnectInfo(peer));
        let answered = router.clone().oneshot(request);
        // Boxed: hyper hands the socket back only from a connection whose futures are Unpin.
        Box::pin(async move {
            let response = answered
                .await
                .unwrap_or_else(|never: Infallible| match never {});
            Ok::<_, Infallible>(response.map(|body| Body::new(Answering { body, _busy: busy })))
        })
    });
    let mut connection = hyper::server::conn::http1::Builder::new()
        .keep_alive(true)
        // The deadlines are this module's, by `Phase`: hyper's own header timeout would
        // also run while a keep-alive connection is idle.
        .header_read_timeout(None)
        .serve_connection(io, service);
    let mut stopping = false;
    loop {
        tokio::select! {
            served = std::future::poll_fn(|cx| connection.poll_without_shutdown(cx)) => {
                if let Err(error) = served {
                    tracing::debug!(%error, %peer, "connection ended");
                }
                break;
            }
            // Also while stopping: a half-sent head must not hold the shutdown up.
            () = overdue(watched.clone(), limits) => {
                tracing::debug!(%peer, "connection closed: no request in time");
                return;
            }
            () = shutdown.cancelled(), if !stopping => {
                Pin::new(&mut connection).graceful_shutdown();
                stopping = true;
            }
        }
    }
    linger(connection.into_parts().io.into_inner().stream).await;
}

/// How long a closing connection still reads what its client sends.
const LINGER: Duration = Duration::from_secs(2);

/// Closes `stream` as a lingering close does: its write side first, then reading and
/// dropping what the client still sends (the rest of a body refused unread) for up to
/// [`LINGER`], so that the client reads the answer instead of a reset.
async fn linger(mut stream: TcpStream) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    if stream.shutdown().await.is_err() {
        return;
    }
    let mut sink = [0u8; 8192];
    let _ = tokio::time::timeout(LINGER, async {
        while let Ok(1..) = stream.read(&mut sink).await {}
    })
    .await;
}

/// Resolves once the connection has stayed past the deadline of its phase.
async fn overdue(mut phase: watch::Receiver<Phase>, limits: ConnectionLimits) {
    loop {
        let deadline = phase.borrow_and_update().deadline(&limits);
        let changed = async {
            if phase.changed().await.is_err() {
                std::future::pending::<()>().await;
            }
        };
        match deadline {
            Some(deadline) => tokio::select! {
                () = tokio::time::sleep_until(deadline) => return,
                () = changed => {}
            },
            None => changed.await,
        }
    }
}

/// A request in flight from its head to the end (or drop) of its response body.
struct Busy(Arc<watch::Sender<Phase>>);

impl Busy {
    fn begin(phase: Arc<watch::Sender<Phase>>) -> Busy {
        phase.send_modify(|phase| {
            *phase = match *phase {
                Phase::Busy(requests) => Phase::Busy(requests + 1),
                _ => Phase::Busy(1),
            }
        });
        Busy(phase)
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        self.0.send_modify(|phase| {
            *phase = match *phase {
                Phase::Busy(requests) if requests > 1 => Phase::Busy(requests - 1),
                _ => Phase::Waiting {
                    since: Instant::now(),
                    kept_alive: true,
                },
            }
        });
    }
}

/// A response body that keeps its connection busy until it is written or dropped.
struct Answering {
    body: Body,
    _busy: Busy,
}

impl http_body::Body for Answering {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.get_mut().body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.body.size_hint()
    }
}

/// The socket, noting when the first bytes of a request head arrive.
struct Watched {
    stream: TcpStream,
    phase: Arc<watch::Sender<Phase>>,
}

impl AsyncRead for Watched {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let read = Pin::new(&mut this.stream).poll_read(cx, buf);
        if buf.filled().len() > before {
            this.phase.send_if_modified(|phase| match *phase {
                Phase::Waiting { .. } => {
                    *phase = Phase::Head {
                        since: Instant::now(),
                    };
                    true
                }
                _ => false,
            });
        }
        read
    }
}

impl AsyncWrite for Watched {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_shutdown(cx)
    }
}

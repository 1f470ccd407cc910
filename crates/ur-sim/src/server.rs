//! A TCP listener that hands every connection to its own task (or a gRPC server
//! on one, [`TcpServer::from_task`]).

use std::future::Future;
use std::net::SocketAddr;
use tokio::net::{TcpListener, TcpStream};
use tokio::task::JoinHandle;

/// A listening server; it and its accept loop stop when dropped (connections
/// already handed out run to their end).
pub struct TcpServer {
    local_addr: SocketAddr,
    task: JoinHandle<()>,
}

impl Drop for TcpServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl TcpServer {
    /// Listens on `bind` (port 0: any free port) and runs `handler` for each
    /// connection, with the connection's number (from 1).
    pub async fn start<F, Fut>(bind: &str, handler: F) -> std::io::Result<Self>
    where
        F: Fn(TcpStream, u64) -> Fut + Send + 'static,
        Fut: Future<Output = ()> + Send + 'static,
    {
        let listener = TcpListener::bind(bind).await?;
        let local_addr = listener.local_addr()?;
        let task = tokio::spawn(async move {
            let mut id = 0;
            while let Ok((stream, _)) = listener.accept().await {
                id += 1;
                tokio::spawn(handler(stream, id));
            }
        });
        Ok(Self { local_addr, task })
    }

    /// A server whose listening task runs already, bound to `local_addr`.
    pub(crate) fn from_task(local_addr: SocketAddr, task: JoinHandle<()>) -> Self {
        Self { local_addr, task }
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }
}

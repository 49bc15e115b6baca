//! A running bridge: its Zenoh session, one thread per route, the status feed, the progress log.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::BridgeConfig;
use crate::error::BridgeError;
use crate::route::{self, RouteContext, RouteCounters, RouteFigures};
use crate::status;

/// How long a route may take to open its iceoryx2 port and Zenoh side.
const OPEN_TIMEOUT: Duration = Duration::from_secs(10);

/// The bridge's closing figures.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeFigures {
    pub instance: String,
    pub stamps: &'static str,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub routes: Vec<RouteFigures>,
    pub status_published: bool,
    pub run_s: f64,
}

/// Runs the bridge until `stop` is set; `on_up` is called once every route is open.
pub fn run(
    cfg: &BridgeConfig,
    stop: Arc<AtomicBool>,
    on_up: impl FnOnce(),
) -> Result<BridgeFigures, BridgeError> {
    let started = Instant::now();
    // Before any thread opens a node: a bad iceoryx2 configuration is one error, said once.
    rtcd_hal::ipc::init().map_err(BridgeError::Ipc)?;
    let status_from = cfg
        .status_from
        .as_deref()
        .map(status::status_file)
        .transpose()?;
    if let Some((_, instance)) = &status_from {
        if *instance != cfg.instance {
            return Err(BridgeError::Config(format!(
                "[status] daemon_config is of instance '{instance}', the bridge's is '{}'",
                cfg.instance
            )));
        }
    }
    let session = crate::session::open(&cfg.listen, &cfg.connect)?;
    let ctx = RouteContext {
        instance: cfg.instance.clone(),
        session: session.clone(),
        stamps: cfg.stamps,
        stop: stop.clone(),
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let mut threads = Vec::new();
    let mut counters = Vec::new();
    let fail = |stop: &AtomicBool, e: BridgeError| {
        stop.store(true, Ordering::Relaxed);
        e
    };
    for r in &cfg.routes {
        let c = Arc::new(RouteCounters::default());
        let t = route::spawn(r.clone(), ctx.clone(), c.clone(), ready_tx.clone())
            .map_err(|e| fail(&stop, BridgeError::Thread(format!("{}: {e}", r.service()))))?;
        threads.push(t);
        counters.push(c);
    }
    for _ in &cfg.routes {
        match ready_rx.recv_timeout(OPEN_TIMEOUT) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(fail(&stop, e)),
            Err(_) => {
                return Err(fail(
                    &stop,
                    BridgeError::Thread(format!(
                        "a route did not open within {} s",
                        OPEN_TIMEOUT.as_secs()
                    )),
                ))
            }
        }
    }
    let status_thread = status_from.map(|(file, instance)| {
        let (session, stop) = (session.clone(), stop.clone());
        std::thread::Builder::new()
            .name("bridge-status".into())
            .spawn(move || status::publish(&session, &file, &instance, &stop))
    });
    let status_thread = status_thread
        .transpose()
        .map_err(|e| fail(&stop, BridgeError::Thread(format!("status: {e}"))))?;
    tracing::info!(
        "rtcd-bridge up: instance '{}', listening on [{}], connecting to [{}], stamps {}, {} route(s){}",
        cfg.instance,
        cfg.listen.join(", "),
        cfg.connect.join(", "),
        cfg.stamps.as_str(),
        cfg.routes.len(),
        if status_thread.is_some() { ", publishing the daemon's status" } else { "" }
    );
    for r in &cfg.routes {
        tracing::info!("route {} {} '{}'", r.service(), r.direction.as_str(), r.key);
    }
    on_up();
    let figures = |counters: &[Arc<RouteCounters>]| -> Vec<RouteFigures> {
        cfg.routes
            .iter()
            .zip(counters)
            .map(|(r, c)| c.figures(r))
            .collect()
    };
    let mut next_progress = Instant::now() + Duration::from_secs_f64(cfg.progress_s);
    let mut failed = None;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
        if cfg.progress_s > 0.0 && Instant::now() >= next_progress {
            next_progress += Duration::from_secs_f64(cfg.progress_s);
            for f in figures(&counters) {
                tracing::info!("{}", f.line());
            }
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        // A route that ended by itself failed: the bridge stops rather than forward half.
        if let Some(i) = threads.iter().position(|t| t.is_finished()) {
            let t = threads.remove(i);
            failed = Some(match t.join() {
                Ok(Err(e)) => e,
                Ok(Ok(())) => BridgeError::Thread("a route ended by itself".into()),
                Err(_) => BridgeError::Thread("a route's thread panicked".into()),
            });
            stop.store(true, Ordering::Relaxed);
        }
    }
    for t in threads {
        match t.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => failed = failed.or(Some(e)),
            Err(_) => {
                failed = failed.or(Some(BridgeError::Thread(
                    "a route's thread panicked".into(),
                )))
            }
        }
    }
    let status_published = status_thread.is_some();
    if let Some(t) = status_thread {
        if let Ok(Err(e)) = t.join() {
            failed = failed.or(Some(e));
        }
    }
    let routes = figures(&counters);
    for f in &routes {
        tracing::info!("{}", f.line());
    }
    let _ = zenoh::Wait::wait(session.close());
    if let Some(e) = failed {
        return Err(e);
    }
    Ok(BridgeFigures {
        instance: cfg.instance.clone(),
        stamps: cfg.stamps.as_str(),
        listen: cfg.listen.clone(),
        connect: cfg.connect.clone(),
        routes,
        status_published,
        run_s: started.elapsed().as_secs_f64(),
    })
}

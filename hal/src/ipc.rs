//! The iceoryx2 backend: nodes, publishers and subscribers of rtcd's wire types, each paired with
//! an event so that a receiver can sleep until a sample arrives. [`IpcBackend`] names it as one
//! [`Backend`] type.
//!
//! Every node is built with `SignalHandlingMode::Disabled`: rtcd handles SIGTERM, SIGINT and
//! SIGHUP through signal-hook, and iceoryx2's own handlers would replace those. Ports of
//! `ipc::Service` are not `Send`: each thread that talks opens its own node and ports.

use core::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

use crate::backend::{Backend, BackendError};
use crate::clock::monotonic_ns;
use crate::device::{GapCounter, PortError, ReadStats, Sink, Source};
pub use crate::ipc_open::IpcOpenError;
use crate::services::{
    node_name, service_name, service_prefix, Channel, Plant, EVENT_MAX_LISTENERS,
    EVENT_MAX_NOTIFIERS, HISTORY_SIZE, MAX_NODES, SAFE_OVERFLOW,
};
use crate::wire::{Header, Stamped, ZeroValid};

/// The iceoryx2 service flavour rtcd uses between processes.
pub type Ipc = ipc::Service;

/// The environment variable naming the iceoryx2 configuration file every rtcd process of one
/// host reads. Unset: iceoryx2's own search (./config, ~/.config/iceoryx2, /etc/iceoryx2) and its
/// defaults. Two iceoryx2 instances on one machine (two network namespaces standing for two
/// hosts, say) need different `[global] root-path` and `prefix` in their files.
pub const ICEORYX2_CONFIG_ENV: &str = "RTCD_ICEORYX2_CONFIG";

/// Sets iceoryx2 up for this process, once: its logging quieted to errors unless IOX2_LOG_LEVEL
/// says otherwise (its "no config file was loaded" warning would otherwise greet every start),
/// and its configuration from the file [`ICEORYX2_CONFIG_ENV`] names, if it is set. Every node
/// and registry query of this crate calls it first; a process that opens iceoryx2 by itself
/// calls it before.
pub fn init() -> Result<(), IpcError> {
    static DONE: std::sync::OnceLock<Result<(), IpcError>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        set_log_level_from_env_or(LogLevel::Error);
        let Some(path) = std::env::var_os(ICEORYX2_CONFIG_ENV) else {
            return Ok(());
        };
        let path = path.to_string_lossy().into_owned();
        let config_error = |reason: String| IpcError::Config {
            path: path.clone(),
            reason,
        };
        let file = FilePath::new(path.as_bytes())
            .map_err(|e| config_error(format!("not a valid file path ({e:?})")))?;
        Config::setup_global_config_from_file(&file)
            .map(|_| ())
            .map_err(|e| config_error(format!("{e:?}")))
    })
    .clone()
}

/// Removes the resources of dead iceoryx2 nodes (processes killed before they could clean up).
/// Returns how many dead nodes were cleaned and how many could not be (no permission).
pub fn clean_dead_nodes() -> Result<(u64, u64), IpcError> {
    init()?;
    let mut cleaned = 0;
    let mut failed = 0;
    Node::<Ipc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(_) => failed += 1,
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| list_error(&e))?;
    Ok((cleaned, failed))
}

/// Calls `f` with the role (the name after `rtcd.<instance>.`) and the state of every node of
/// this instance that iceoryx2 can read the details of, until `f` says stop.
fn for_each_node_of(
    instance: &str,
    mut f: impl FnMut(&str, NodeState<Ipc>) -> CallbackProgression,
) -> Result<(), IpcError> {
    init()?;
    let prefix = node_name(instance, "");
    Node::<Ipc>::list(Config::global_config(), |state| {
        let details = match &state {
            NodeState::Alive(v) => v.details().clone(),
            NodeState::Dead(v) => v.details().clone(),
            _ => None,
        };
        match details
            .as_ref()
            .and_then(|d| d.name().as_str().strip_prefix(&prefix))
        {
            Some(role) => f(role, state),
            None => CallbackProgression::Continue,
        }
    })
    .map_err(|e| list_error(&e))
}

/// Removes the resources of this instance's dead nodes and calls `on_dead` with each one's role.
/// iceoryx2 sees a node dead as soon as its process has died: the process's lock on the node's
/// monitor is released by the kernel. Returns the number of dead nodes found.
pub fn reap_dead_nodes(instance: &str, mut on_dead: impl FnMut(&str)) -> Result<u64, IpcError> {
    // Told first, cleaned in a second pass: the cleaning takes milliseconds a node, and the
    // first dead node's plant must not wait for the others' cleaning.
    let mut found = 0;
    for_each_node_of(instance, |role, state| {
        if let NodeState::Dead(_) = state {
            found += 1;
            on_dead(role);
        }
        CallbackProgression::Continue
    })?;
    if found > 0 {
        for_each_node_of(instance, |_, state| {
            if let NodeState::Dead(view) = state {
                let _ = view.try_remove_stale_resources();
            }
            CallbackProgression::Continue
        })?;
    }
    Ok(found)
}

/// The nodes of this instance: the live ones' roles and process ids, and how many are dead.
pub fn instance_nodes(instance: &str) -> Result<(Vec<(String, i32)>, u64), IpcError> {
    let mut alive = Vec::new();
    let mut dead = 0;
    for_each_node_of(instance, |role, state| {
        match state {
            NodeState::Alive(view) => {
                if let Ok(pid) = view.id().pid::<Ipc>() {
                    alive.push((role.to_string(), pid.value()));
                }
            }
            NodeState::Dead(_) => dead += 1,
            _ => {}
        }
        CallbackProgression::Continue
    })?;
    Ok((alive, dead))
}

/// What of this instance is left in iceoryx2's registry: its nodes (alive or dead) and its
/// services. Both zero once every process of the instance has ended cleanly.
pub fn instance_resources(instance: &str) -> Result<(u64, u64), IpcError> {
    let mut nodes = 0;
    for_each_node_of(instance, |_, _| {
        nodes += 1;
        CallbackProgression::Continue
    })?;
    init()?;
    let service_prefix = service_prefix(instance);
    let mut services = 0;
    <Ipc as iceoryx2::service::Service>::list(Config::global_config(), |s| {
        if s.static_details
            .name()
            .as_str()
            .starts_with(&service_prefix)
        {
            services += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List(format!("cannot list iceoryx2 services: {e:?}")))?;
    Ok((nodes, services))
}

fn list_error(e: &iceoryx2::node::NodeListFailure) -> IpcError {
    IpcError::List(match e {
        iceoryx2::node::NodeListFailure::InsufficientPermissions => {
            "cannot list iceoryx2 nodes: insufficient permissions (iceoryx2's folder, /tmp/iceoryx2 by default, belongs to another user: run as that user or set up iceoryx2 for several users)".to_string()
        }
        e => format!("cannot list iceoryx2 nodes: {e:?}"),
    })
}

/// Why iceoryx2 could not be used. Its text is one line naming the node or service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IpcError {
    /// iceoryx2's registry of nodes or services could not be read.
    List(String),
    /// The iceoryx2 configuration file named by [`ICEORYX2_CONFIG_ENV`] could not be used.
    Config { path: String, reason: String },
    /// The process's node could not be created.
    Node { name: String, reason: String },
    /// A port of instance `instance` could not be opened.
    Port {
        instance: String,
        error: BackendError,
    },
    /// A waker could not be made on a service.
    Waker { service: String, reason: String },
}

impl core::fmt::Display for IpcError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            IpcError::List(why) => f.write_str(why),
            IpcError::Config { path, reason } => write!(
                f,
                "cannot use the iceoryx2 configuration {path} (from {ICEORYX2_CONFIG_ENV}): {reason}"
            ),
            IpcError::Node { name, reason } => {
                write!(f, "cannot create iceoryx2 node '{name}': {reason}")
            }
            IpcError::Port { instance, error } => match *error {
                BackendError::SinkTaken { plant, channel } => write!(
                    f,
                    "another process already publishes on '{}': is a second instance '{instance}' running?",
                    service_name(instance, plant, channel)
                ),
                BackendError::TypeMismatch { plant, channel } => write!(
                    f,
                    "cannot open service '{}': it carries another message type (a binary of another version?)",
                    service_name(instance, plant, channel)
                ),
                BackendError::Ipc {
                    plant,
                    channel,
                    cause,
                } => write!(
                    f,
                    "{} '{}': {:?}",
                    cause.what(),
                    service_name(instance, plant, channel),
                    cause.reason()
                ),
                e => write!(f, "{e}"),
            },
            IpcError::Waker { service, reason } => {
                write!(f, "cannot create a waker on '{service}': {reason}")
            }
        }
    }
}

impl std::error::Error for IpcError {}

impl From<IpcError> for String {
    fn from(e: IpcError) -> Self {
        e.to_string()
    }
}

/// Why this process cannot use iceoryx2's folder (root path), if that is the reason: its shared
/// memory and folders are the creating user's alone (mode 0600/0750 in iceoryx2 0.10), so a
/// process of another user is refused — on purpose. None when the folder is usable or absent.
pub fn no_access_to_root() -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let root = Config::global_config()
        .global
        .root_path()
        .as_str()
        .to_string();
    let meta = std::fs::metadata(&root).ok()?;
    let c = std::ffi::CString::new(root.clone()).ok()?;
    // SAFETY: access(2) reads a NUL-terminated path and has no memory effects.
    let ok = unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK | libc::X_OK) } == 0;
    (!ok).then(|| {
        format!(
            "no access to iceoryx2's folder {root} (owner uid {}, mode {:o}): rtcd's shared memory is its user's alone; run every rtcd process as that user (README, \"Least privilege\")",
            meta.uid(),
            meta.mode() & 0o7777
        )
    })
}

/// Whether a live node of this name exists (another process of the same role and instance).
pub fn live_node_exists(instance: &str, role: &str) -> Result<bool, IpcError> {
    init()?;
    let mut found = false;
    for_each_node_of(instance, |r, state| {
        if r == role && matches!(state, NodeState::Alive(_)) {
            found = true;
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    })?;
    Ok(found)
}

/// The iceoryx2 backend as one type: ports open on an [`IpcNode`] and stamp with
/// CLOCK_MONOTONIC.
#[derive(Debug, Clone, Copy)]
pub struct IpcBackend;

impl Backend for IpcBackend {
    type Endpoint = IpcNode;
    type Source<T: Stamped> = IpcSubscriber<T>;
    type Sink<T: Stamped> = IpcPublisher<T>;

    fn now_ns(_: &IpcNode) -> u64 {
        monotonic_ns()
    }

    fn source<T: Stamped>(
        node: &IpcNode,
        plant: Plant,
        channel: Channel,
    ) -> Result<IpcSubscriber<T>, BackendError> {
        let fail = failed(plant, channel);
        let name = service_name(&node.instance, plant, channel);
        let subscriber = node
            .pubsub::<T>(&name, plant, channel)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail(IpcOpenError::Subscriber(e)))?;
        let listener = node
            .event(&name, plant, channel)?
            .listener_builder()
            .create()
            .map_err(|e| fail(IpcOpenError::Listener(e)))?;
        Ok(IpcSubscriber {
            subscriber,
            listener,
            gaps: GapCounter::default(),
        })
    }

    /// The only publisher of a plant's channel; a second one is [`BackendError::SinkTaken`].
    fn sink<T: Stamped>(
        node: &IpcNode,
        plant: Plant,
        channel: Channel,
    ) -> Result<IpcPublisher<T>, BackendError> {
        let fail = failed(plant, channel);
        let name = service_name(&node.instance, plant, channel);
        let service = node.pubsub::<T>(&name, plant, channel)?;
        let publisher = service.publisher_builder().create().map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => {
                BackendError::SinkTaken { plant, channel }
            }
            e => fail(IpcOpenError::Publisher(e)),
        })?;
        let notifier = node
            .event(&name, plant, channel)?
            .notifier_builder()
            .create()
            .map_err(|e| fail(IpcOpenError::Notifier(e)))?;
        Ok(IpcPublisher {
            publisher,
            notifier,
            seq: 0,
            written: WrittenSlots::default(),
        })
    }
}

/// The error of a failed step of opening a plant's channel.
fn failed(plant: Plant, channel: Channel) -> impl Fn(IpcOpenError) -> BackendError {
    move |cause| BackendError::Ipc {
        plant,
        channel,
        cause,
    }
}

type PubSubFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Ipc>;

/// One process role's view of one rtcd instance.
pub struct IpcNode {
    node: Node<Ipc>,
    instance: String,
}

impl IpcNode {
    /// Opens a node named after the role (e.g. "daemon", "plant", "actuator-conveyor").
    pub fn open(instance: &str, role: &str) -> Result<Self, IpcError> {
        init()?;
        let name = node_name(instance, role);
        let node_name = NodeName::new(&name).map_err(|e| IpcError::Node {
            name: name.clone(),
            reason: format!("not a valid node name: {e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| IpcError::Node {
                name: name.clone(),
                reason: no_access_to_root().unwrap_or_else(|| format!("{e:?}")),
            })?;
        Ok(Self {
            node,
            instance: instance.to_string(),
        })
    }

    pub fn instance(&self) -> &str {
        &self.instance
    }

    fn pubsub<T: Stamped>(
        &self,
        name: &str,
        plant: Plant,
        channel: Channel,
    ) -> Result<PubSubFactory<T>, BackendError> {
        let fail = failed(plant, channel);
        let sname = ServiceName::new(name).map_err(|e| fail(IpcOpenError::ServiceName(e)))?;
        self.node
            .service_builder(&sname)
            .publish_subscribe::<T>()
            .max_publishers(channel.max_publishers())
            .max_subscribers(channel.max_subscribers())
            .subscriber_max_buffer_size(channel.subscriber_buffer())
            .history_size(HISTORY_SIZE)
            .enable_safe_overflow(SAFE_OVERFLOW)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                ) => BackendError::TypeMismatch { plant, channel },
                e => fail(IpcOpenError::Service(e)),
            })
    }

    fn event(
        &self,
        name: &str,
        plant: Plant,
        channel: Channel,
    ) -> Result<EventFactory, BackendError> {
        let fail = failed(plant, channel);
        let sname = ServiceName::new(name).map_err(|e| fail(IpcOpenError::ServiceName(e)))?;
        self.node
            .service_builder(&sname)
            .event()
            .max_notifiers(EVENT_MAX_NOTIFIERS)
            .max_listeners(EVENT_MAX_LISTENERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| fail(IpcOpenError::EventService(e)))
    }

    fn port_error(&self, error: BackendError) -> IpcError {
        IpcError::Port {
            instance: self.instance.clone(),
            error,
        }
    }

    /// The only publisher of a plant's channel. A second one (a second daemon, plant or actuator
    /// of the same instance) is refused with a message that says so.
    pub fn publisher<T: Stamped>(
        &self,
        plant: Plant,
        channel: Channel,
    ) -> Result<IpcPublisher<T>, IpcError> {
        IpcBackend::sink(self, plant, channel).map_err(|e| self.port_error(e))
    }

    pub fn subscriber<T: Stamped>(
        &self,
        plant: Plant,
        channel: Channel,
    ) -> Result<IpcSubscriber<T>, IpcError> {
        IpcBackend::source(self, plant, channel).map_err(|e| self.port_error(e))
    }
}

/// Wakes a process's own [`IpcSubscriber::wait`] on a channel's event, from another thread: so
/// that a wait can end at a precise deadline. iceoryx2 0.10's timed wait is a socket receive
/// timeout, which the kernel rounds to its tick (4 ms at HZ 250); a thread on an absolute
/// clock_nanosleep plus this notifier ends the wait within microseconds of the deadline.
pub struct IpcWaker {
    notifier: Notifier<Ipc>,
}

impl IpcWaker {
    pub fn wake(&self) -> Result<(), PortError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|_| PortError::Notify)
    }
}

impl IpcNode {
    /// A waker for the subscribers of a plant's channel in this process (it notifies the event
    /// the channel's publisher notifies; a spurious wake-up is harmless to every reader).
    pub fn waker(&self, plant: Plant, channel: Channel) -> Result<IpcWaker, IpcError> {
        let name = service_name(&self.instance, plant, channel);
        let notifier = self
            .event(&name, plant, channel)
            .map_err(|e| self.port_error(e))?
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::Waker {
                service: name.clone(),
                reason: format!("{e:?}"),
            })?;
        Ok(IpcWaker { notifier })
    }
}

/// Publishes one wire type, stamping every sample, and raises the paired event after each send.
pub struct IpcPublisher<T: Stamped> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    seq: u64,
    written: WrittenSlots,
}

/// The slots of a publisher's pool that already hold a whole value it wrote, by address. A
/// publisher's pool is its own data segment, mapped once; a slot not recorded (more slots than
/// there is room for) is zeroed at every use.
#[derive(Debug, Clone, Copy)]
struct WrittenSlots {
    addrs: [usize; WRITTEN_SLOTS],
    n: usize,
}

/// Slots remembered; a frame channel's pool holds a handful.
const WRITTEN_SLOTS: usize = 64;

impl Default for WrittenSlots {
    fn default() -> Self {
        Self {
            addrs: [0; WRITTEN_SLOTS],
            n: 0,
        }
    }
}

impl WrittenSlots {
    /// Whether the slot at `addr` is used for the first time (it must be zeroed); records it.
    fn first_use(&mut self, addr: usize) -> bool {
        if self.addrs[..self.n].contains(&addr) {
            return false;
        }
        if self.n < WRITTEN_SLOTS {
            self.addrs[self.n] = addr;
            self.n += 1;
        }
        true
    }
}

impl<T: Stamped> IpcPublisher<T> {
    /// Samples sent so far (the last sequence number).
    pub fn sent(&self) -> u64 {
        self.seq
    }

    /// Fault injection: the next send reuses the previous sample's sequence number, as a stuck
    /// publisher would.
    pub fn repeat_last_seq(&mut self) {
        self.seq = self.seq.saturating_sub(1);
    }
}

impl<T: Stamped + ZeroValid> IpcPublisher<T> {
    /// Loans a sample from shared memory, lets `fill` write it in place, stamps and sends it:
    /// for payloads too large to build on the stack (a sonar frame). Nothing is copied. The slot
    /// holds zeros the first time this publisher uses it, and the value it last sent from it
    /// after that ([`Sink::send_in_place`]): zeroing the whole frame before every send would
    /// cost a memset of it each time (about 7 us for the sonar frame's 467 KB on this project's
    /// 2-core VM, 18 us for 1 MiB, measured in `rtcd-latency ipc`'s round trip).
    pub fn send_in_place(&mut self, fill: impl FnOnce(&mut T)) -> Result<Header, PortError> {
        self.loan_fill_send(fill, |seq| Header {
            seq,
            stamp_ns: monotonic_ns(),
        })
    }

    /// Like [`Self::send_in_place`], with the header given instead of this publisher's own: a
    /// message relayed from another host keeps its sequence number (so that the receiver counts
    /// what the whole path lost) and carries a stamp the relay translated into this host's
    /// clock. This publisher's sequence continues from the relayed one.
    pub fn forward_in_place(
        &mut self,
        header: Header,
        fill: impl FnOnce(&mut T),
    ) -> Result<Header, PortError> {
        self.loan_fill_send(fill, |_| header)
    }

    fn loan_fill_send(
        &mut self,
        fill: impl FnOnce(&mut T),
        header: impl FnOnce(u64) -> Header,
    ) -> Result<Header, PortError> {
        let mut sample = self.publisher.loan_uninit().map_err(|_| PortError::Loan)?;
        let slot = sample.payload_mut().as_mut_ptr();
        let first_use = self.written.first_use(slot as usize);
        // SAFETY: the slot is a loaned, exclusively owned payload of size_of::<T>(). On its
        // first use it is zeroed, and all-zero bytes are a valid T (ZeroValid); after that it
        // holds the whole T this publisher wrote into it before (its pool is its own segment,
        // never written by another process), so it is initialised either way.
        let value = unsafe {
            if first_use {
                core::ptr::write_bytes(slot, 0, 1);
            }
            &mut *slot
        };
        fill(value);
        let header = header(self.seq + 1);
        self.seq = header.seq;
        *value.header_mut() = header;
        // SAFETY: initialised above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|_| PortError::Send)?;
        self.notifier.notify().map_err(|_| PortError::Notify)?;
        Ok(header)
    }
}

impl<T: Stamped> IpcPublisher<T> {
    /// Sends `value` stamped `stamp_ns`: when it was sampled, not when it leaves (a simulated
    /// sensor stamps its sample with the time its physics stands at, so that a publisher delayed
    /// between sampling and sending does not make two samples look closer in time than they are).
    pub fn send_sampled_at(&mut self, value: T, stamp_ns: u64) -> Result<Header, PortError> {
        self.send_stamped(value, || stamp_ns)
    }

    /// The sequence number first (a failed loan still leaves its gap), then the loan and the
    /// copy into it, then the stamp `stamp()` gives, written in place, then the send and the
    /// event: the copy is not in the receiver's latency.
    fn send_stamped(&mut self, value: T, stamp: impl FnOnce() -> u64) -> Result<Header, PortError> {
        self.seq += 1;
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|_| PortError::Loan)?
            .write_payload(value);
        let header = Header {
            seq: self.seq,
            stamp_ns: stamp(),
        };
        *sample.payload_mut().header_mut() = header;
        sample.send().map_err(|_| PortError::Send)?;
        self.notifier.notify().map_err(|_| PortError::Notify)?;
        Ok(header)
    }
}

impl<T: Stamped> Sink<T> for IpcPublisher<T> {
    fn send(&mut self, value: T) -> Result<Header, PortError> {
        // Stamped after the loan, just before the send, so that a receiver's latency is the
        // transport's, not the pool allocation's (0.25 us of 0.8 us one-way at 64 B, measured
        // with `rtcd-latency ipc`).
        self.send_stamped(value, monotonic_ns)
    }

    fn send_in_place(&mut self, fill: impl FnOnce(&mut T)) -> Result<Header, PortError>
    where
        T: ZeroValid,
    {
        IpcPublisher::send_in_place(self, fill)
    }
}

/// Receives one wire type; counts sequence gaps; can sleep on the paired event.
pub struct IpcSubscriber<T: Stamped> {
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    gaps: GapCounter,
}

impl<T: Stamped> IpcSubscriber<T> {
    /// Sleeps until the publisher raises the event or `timeout` passes; true if woken by an event.
    /// Spurious or stale events are possible: read the port after waking.
    pub fn wait(&self, timeout: Duration) -> Result<bool, PortError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map(|n| n > 0)
            .map_err(|_| PortError::Receive)
    }

    /// Consumes pending events without sleeping (so that the next `wait` sleeps).
    pub fn clear_events(&self) -> Result<(), PortError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|_| PortError::Receive)
    }

    /// The oldest pending sample, for readers that must see every one (the actuator).
    pub fn receive_one(&mut self) -> Result<Option<T>, PortError> {
        self.with_oldest(|v| *v)
    }

    /// The oldest pending sample handed to `f` in place (shared memory, no copy), for readers
    /// that must see every one.
    pub fn with_oldest<R>(&mut self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, PortError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                let r = f(&sample);
                self.gaps.record(Stamped::header(&*sample).seq);
                Ok(Some(r))
            }
            Ok(None) => Ok(None),
            Err(_) => Err(PortError::Receive),
        }
    }

    /// Drops all but the newest pending sample and hands that one to `f` in place (shared
    /// memory, no copy); the samples skipped count as superseded, gaps as gaps.
    pub fn with_latest<R>(&mut self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, PortError> {
        self.read_latest_with(f).map(|(r, _)| r)
    }

    pub fn gap_counter(&self) -> &GapCounter {
        &self.gaps
    }
}

impl<T: Stamped> Source<T> for IpcSubscriber<T> {
    fn read_latest(&mut self) -> Result<(Option<T>, ReadStats), PortError> {
        let mut latest = None;
        let mut stats = ReadStats::default();
        let gaps_before = self.gaps.gaps;
        while let Some(value) = self.receive_one()? {
            stats.taken += 1;
            latest = Some(value);
        }
        // Samples taken but not returned are not lost: they were superseded by a newer one.
        stats.gaps = self.gaps.gaps - gaps_before;
        Ok((latest, stats))
    }

    fn read_latest_with<R>(
        &mut self,
        f: impl FnOnce(&T) -> R,
    ) -> Result<(Option<R>, ReadStats), PortError> {
        let mut latest = None;
        let mut stats = ReadStats::default();
        let gaps_before = self.gaps.gaps;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    self.gaps.record(Stamped::header(&*sample).seq);
                    stats.taken += 1;
                    // The previous sample goes back to the publisher's pool here.
                    latest = Some(sample);
                }
                Ok(None) => break,
                Err(_) => return Err(PortError::Receive),
            }
        }
        stats.gaps = self.gaps.gaps - gaps_before;
        Ok((latest.map(|s| f(&*s)), stats))
    }

    fn read_oldest(&mut self) -> Result<Option<T>, PortError> {
        self.receive_one()
    }

    fn totals(&self) -> GapCounter {
        self.gaps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slot_is_zeroed_on_its_first_use_only_and_unrecorded_slots_always() {
        let mut w = WrittenSlots::default();
        assert!(w.first_use(0x1000));
        assert!(!w.first_use(0x1000));
        assert!(w.first_use(0x2000));
        for i in 0..2 * WRITTEN_SLOTS {
            w.first_use(0x10_0000 + i * 64);
        }
        // Beyond the room: a slot that could not be recorded is a first use every time.
        let late = 0x10_0000 + (2 * WRITTEN_SLOTS - 1) * 64;
        assert!(w.first_use(late) && w.first_use(late));
        assert!(!w.first_use(0x2000));
    }
}

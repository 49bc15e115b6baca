//! Why opening an iceoryx2 port failed: the step and iceoryx2's own reason. Apart from
//! [`crate::ipc`] so that [`crate::backend::BackendError`] can carry it without the backend
//! trait and its iceoryx2 implementation importing each other.

use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;

/// The step of opening an iceoryx2 port that failed, with iceoryx2's reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IpcOpenError {
    ServiceName(ServiceNameError),
    Service(PublishSubscribeOpenOrCreateError),
    EventService(EventOpenOrCreateError),
    Publisher(PublisherCreateError),
    Subscriber(SubscriberCreateError),
    Notifier(NotifierCreateError),
    Listener(ListenerCreateError),
}

impl IpcOpenError {
    /// What failed, in words that the service's name completes ("cannot publish on").
    pub fn what(&self) -> &'static str {
        match self {
            IpcOpenError::ServiceName(_) => "invalid service name",
            IpcOpenError::Service(_) => "cannot open service",
            IpcOpenError::EventService(_) => "cannot open event service",
            IpcOpenError::Publisher(_) => "cannot publish on",
            IpcOpenError::Subscriber(_) => "cannot subscribe to",
            IpcOpenError::Notifier(_) => "cannot notify on",
            IpcOpenError::Listener(_) => "cannot listen on",
        }
    }

    /// iceoryx2's reason.
    pub fn reason(&self) -> &dyn core::fmt::Debug {
        match self {
            IpcOpenError::ServiceName(e) => e,
            IpcOpenError::Service(e) => e,
            IpcOpenError::EventService(e) => e,
            IpcOpenError::Publisher(e) => e,
            IpcOpenError::Subscriber(e) => e,
            IpcOpenError::Notifier(e) => e,
            IpcOpenError::Listener(e) => e,
        }
    }
}

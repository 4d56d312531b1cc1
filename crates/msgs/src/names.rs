use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

/// The services of a cell. Names are `deltacell/<cell>/<topic>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// [`crate::PlantState`], plant → controller, trajectory, logger.
    State,
    /// [`crate::Setpoint`], trajectory → controller, logger.
    Setpoint,
    /// [`crate::Command`], controller → plant, logger.
    Command,
    /// [`crate::Applied`], plant → logger.
    Applied,
    /// [`crate::Status`], every role → supervisor, plant (logger progress), logger.
    Status,
    /// [`crate::Control`], supervisor → every role.
    Control,
}

impl Topic {
    fn path(self) -> &'static str {
        match self {
            Self::State => "plant/state",
            Self::Setpoint => "trajectory/setpoint",
            Self::Command => "controller/command",
            Self::Applied => "plant/applied",
            Self::Status => "status",
            Self::Control => "supervisor/control",
        }
    }
}

/// One cell's view of the wire: its name, iceoryx2 config (own prefix) and QoS.
#[derive(Debug, Clone)]
pub struct Cell {
    name: String,
    config: Config,
    /// Buffer of each subscriber of the cycle topics: the logger's worst lag.
    buffer: usize,
}

/// Publishers per status service: one per role plus a spare for a bridge's helper.
const STATUS_PUBLISHERS: usize = 6;

impl Cell {
    /// The cell `name` (already validated: `[A-Za-z0-9_-]{1,64}`), whose subscribers
    /// buffer up to `buffer` samples of each cycle topic.
    ///
    /// # Panics
    /// If the prefix derived from `name` is not a valid file name (it is, for
    /// validated names).
    #[must_use]
    pub fn new(name: &str, buffer: usize) -> Self {
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(Self::prefix_of(name).as_bytes()).expect("validated cell name");
        Self {
            name: name.to_string(),
            config,
            buffer,
        }
    }

    /// The iceoryx2 prefix of cell `name`: `dc_<name>_`. Shared memory and service
    /// files of different cells never meet.
    #[must_use]
    pub fn prefix_of(name: &str) -> String {
        format!("dc_{name}_")
    }

    /// The cell's name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The iceoryx2 configuration every node of this cell uses.
    #[must_use]
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Subscriber buffer of the cycle topics.
    #[must_use]
    pub fn buffer(&self) -> usize {
        self.buffer
    }

    /// The service name of `topic`.
    ///
    /// # Errors
    /// If the name is not a valid service name (cannot happen for validated names).
    pub fn service_name(
        &self,
        topic: Topic,
    ) -> Result<ServiceName, iceoryx2::service::service_name::ServiceNameError> {
        ServiceName::new(&format!("deltacell/{}/{}", self.name, topic.path()))
    }

    /// The name of the wake-up event of `role`: the senders it waits for notify it.
    ///
    /// # Errors
    /// As [`Self::service_name`].
    pub fn wake_name(
        &self,
        role: crate::Role,
    ) -> Result<ServiceName, iceoryx2::service::service_name::ServiceNameError> {
        ServiceName::new(&format!("deltacell/{}/wake/{}", self.name, role.name()))
    }

    /// A node of this cell, with iceoryx2's own signal handling off (the roles handle
    /// SIGINT/SIGTERM themselves).
    ///
    /// # Errors
    /// iceoryx2's node creation error.
    pub fn node(
        &self,
        name: &str,
    ) -> Result<Node<ipc::Service>, Box<dyn std::error::Error + Send + Sync>> {
        Ok(NodeBuilder::new()
            .name(&NodeName::new(name)?)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()?)
    }

    /// Removes what iceoryx2 leaves of this cell after every node is gone: one
    /// `<prefix>…global_mgmt` segment in `/dev/shm` per prefix. Does nothing while
    /// any node of the cell, alive or dead, is listed (deleting shared memory under a
    /// live service corrupts it). Returns the number of files removed.
    ///
    /// # Errors
    /// iceoryx2's node listing error, or an I/O error reading `/dev/shm`.
    pub fn remove_leftovers(&self) -> Result<usize, Box<dyn std::error::Error + Send + Sync>> {
        let mut nodes = 0usize;
        Node::<ipc::Service>::list(&self.config, |_| {
            nodes += 1;
            CallbackProgression::Continue
        })?;
        if nodes > 0 {
            return Ok(0);
        }
        let prefix = Self::prefix_of(&self.name);
        let mut removed = 0;
        for entry in std::fs::read_dir("/dev/shm")? {
            let name = entry?.file_name();
            let name = name.to_string_lossy();
            if name.starts_with(&prefix) && name.ends_with(".global_mgmt") {
                std::fs::remove_file(std::path::Path::new("/dev/shm").join(name.as_ref()))?;
                removed += 1;
            }
        }
        Ok(removed)
    }

    /// QoS of every service, in one place: (max publishers, max subscribers, buffer,
    /// safe overflow). Cycle topics overflow safely (dropping the oldest, which the
    /// logger detects by cycle number) so that no reader can ever block the cycle.
    #[must_use]
    pub fn qos(&self, topic: Topic) -> Qos {
        match topic {
            Topic::State => Qos {
                publishers: 1,
                subscribers: 4,
                buffer: self.buffer,
            },
            // Setpoint: controller, logger, the plant (which names a starved
            // controller's cause), one spare. Command: plant, logger, one spare.
            Topic::Setpoint | Topic::Command => Qos {
                publishers: 1,
                subscribers: 4,
                buffer: self.buffer,
            },
            Topic::Applied => Qos {
                publishers: 1,
                subscribers: 2,
                buffer: self.buffer,
            },
            Topic::Status => Qos {
                publishers: STATUS_PUBLISHERS,
                subscribers: 4,
                buffer: 256,
            },
            Topic::Control => Qos {
                publishers: 1,
                subscribers: 6,
                buffer: 16,
            },
        }
    }

    /// Opens (or creates) the publish-subscribe service of `topic` with its QoS.
    ///
    /// # Errors
    /// iceoryx2's open/create error (e.g. a type mismatch with another build).
    pub fn open<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        node: &Node<ipc::Service>,
        topic: Topic,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        Box<dyn std::error::Error + Send + Sync>,
    > {
        let q = self.qos(topic);
        let name = self.service_name(topic)?;
        // Roles start together: a service another process is still creating
        // answers `HangsInCreation` for a moment; retry for up to a second.
        let mut tries = 0;
        loop {
            let r = node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .max_publishers(q.publishers)
                .max_subscribers(q.subscribers)
                .max_nodes(12)
                .subscriber_max_buffer_size(q.buffer)
                .history_size(0)
                .enable_safe_overflow(true)
                .open_or_create();
            match r {
                Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::HangsInCreation,
                )) if tries < CREATION_RETRIES => {
                    tries += 1;
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
                r => return Ok(r?),
            }
        }
    }

    /// Opens (or creates) the wake-up event of `role`.
    ///
    /// # Errors
    /// iceoryx2's open/create error.
    pub fn open_wake(
        &self,
        node: &Node<ipc::Service>,
        role: crate::Role,
    ) -> Result<
        iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
        Box<dyn std::error::Error + Send + Sync>,
    > {
        Ok(node
            .service_builder(&self.wake_name(role)?)
            .event()
            .max_notifiers(6)
            .max_listeners(2)
            .max_nodes(12)
            .open_or_create()?)
    }
}

/// Quality of service of one topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Most publishers.
    pub publishers: usize,
    /// Most subscribers.
    pub subscribers: usize,
    /// Subscriber buffer (samples).
    pub buffer: usize,
}

/// Retries of a service open that finds it still being created (10 ms apart).
const CREATION_RETRIES: u32 = 100;

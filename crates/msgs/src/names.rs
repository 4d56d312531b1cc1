use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use crate::{AccessError, CellError};
use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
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
    /// [`crate::Parameters`], supervisor → every role: an operator's change.
    Parameters,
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
            Self::Parameters => "supervisor/parameters",
        }
    }
}

/// A topic with the sample it carries: [`Cell::open`] and [`Cell::subscriber`]
/// take one of [`topic`]'s constants, so that a port of one sample type on
/// another's topic does not compile.
///
/// ```no_run
/// # use deltacell_msgs::{Cell, Command, topic};
/// # use iceoryx2::prelude::*;
/// fn commands(cell: &Cell, node: &Node<ipc::Service>) {
///     let _sub = cell.subscriber::<Command>(node, topic::COMMAND);
/// }
/// ```
///
/// ```compile_fail
/// # use deltacell_msgs::{Cell, Command, topic};
/// # use iceoryx2::prelude::*;
/// fn commands(cell: &Cell, node: &Node<ipc::Service>) {
///     // A Command port on the state's topic: a type error.
///     let _sub = cell.subscriber::<Command>(node, topic::STATE);
/// }
/// ```
#[derive(Debug)]
pub struct SampleTopic<T> {
    /// The topic.
    pub topic: Topic,
    sample: std::marker::PhantomData<fn() -> T>,
}

impl<T> Clone for SampleTopic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for SampleTopic<T> {}

impl<T> SampleTopic<T> {
    const fn of(topic: Topic) -> Self {
        Self {
            topic,
            sample: std::marker::PhantomData,
        }
    }
}

/// The cell's topics, each with its sample type.
pub mod topic {
    use super::{SampleTopic, Topic};
    use crate::{Applied, Command, Control, Parameters, PlantState, Setpoint, Status};

    /// `plant/state`: [`PlantState`], plant → controller, trajectory, logger.
    pub const STATE: SampleTopic<PlantState> = SampleTopic::of(Topic::State);
    /// `trajectory/setpoint`: [`Setpoint`], trajectory → controller, logger.
    pub const SETPOINT: SampleTopic<Setpoint> = SampleTopic::of(Topic::Setpoint);
    /// `controller/command`: [`Command`], controller → plant, logger.
    pub const COMMAND: SampleTopic<Command> = SampleTopic::of(Topic::Command);
    /// `plant/applied`: [`Applied`], plant → logger.
    pub const APPLIED: SampleTopic<Applied> = SampleTopic::of(Topic::Applied);
    /// `status`: [`Status`], every role → supervisor, plant, logger.
    pub const STATUS: SampleTopic<Status> = SampleTopic::of(Topic::Status);
    /// `supervisor/control`: [`Control`], supervisor → every role.
    pub const CONTROL: SampleTopic<Control> = SampleTopic::of(Topic::Control);
    /// `supervisor/parameters`: [`Parameters`], supervisor → every role.
    pub const PARAMETERS: SampleTopic<Parameters> = SampleTopic::of(Topic::Parameters);
}

/// One cell's view of the wire: its name, iceoryx2 config (own root path and
/// prefix) and QoS.
///
/// Where the cell's iceoryx2 files live is derived here, the same in every process
/// of the cell (same user, same environment, same config file):
/// - the **root path** (service and node files, event sockets):
///   `$XDG_RUNTIME_DIR/deltacell/iceoryx2/` when `XDG_RUNTIME_DIR` is an absolute
///   folder of this user with mode 0700, else `<temp dir>/deltacell-<uid>/iceoryx2/`
///   (the temp dir is `$TMPDIR` or `/tmp`); the folder `deltacell/` or
///   `deltacell-<uid>/` is created `0700` and refused if it belongs to another user
///   or has another mode; or `[cell] ipc_dir` as given (see [`Cell::with_ipc_dir`]),
///   whose group and mode are the operator's;
/// - the **prefix** of every file, in `/dev/shm` as under the root path:
///   `dc<uid>_<cell>_`, where uid is this user's, or with `ipc_dir` the uid that
///   owns that folder (so that every user of a shared folder derives the same).
#[derive(Debug, Clone)]
pub struct Cell {
    name: String,
    config: Config,
    /// Buffer of each subscriber of the cycle topics: the logger's worst lag.
    buffer: usize,
    /// The root path (as given to iceoryx2).
    root: PathBuf,
    /// The folder that must be this user's alone (mode 0700), created if missing:
    /// the per-user default's `deltacell[-<uid>]`; `None` with `[cell] ipc_dir`.
    private: Option<PathBuf>,
    prefix: String,
}

/// Publishers per status service: one per role plus a spare for a bridge's helper.
const STATUS_PUBLISHERS: usize = 6;

/// Longest path of a Unix socket (`sun_path` less its NUL).
const MAX_SOCKET_PATH: usize = 107;

/// Where shared memory segments appear (POSIX `shm_open` on Linux).
const SHM_DIR: &str = "/dev/shm";

impl Cell {
    /// The cell `name` (already validated: `[A-Za-z0-9_-]{1,64}`), whose subscribers
    /// buffer up to `buffer` samples of each cycle topic, in this user's own place
    /// (see [`Cell`]); a cell of a config file is [`Cell::with_ipc_dir`] with its
    /// `[cell] ipc_dir`. Touches nothing: [`Cell::check_access`] and [`Cell::node`]
    /// create the folder.
    ///
    /// # Panics
    /// If the prefix derived from `name` is not a valid file name or the root path
    /// not a valid iceoryx2 path (they are, for validated names and `ipc_dir`s).
    #[must_use]
    pub fn new(name: &str, buffer: usize) -> Self {
        Self::with_ipc_dir(name, buffer, None)
    }

    /// As [`Cell::new`], with the place given: `ipc_dir` (`[cell] ipc_dir`), or
    /// `None` for this user's own place.
    ///
    /// # Panics
    /// As [`Cell::new`].
    #[must_use]
    pub fn with_ipc_dir(name: &str, buffer: usize, ipc_dir: Option<&Path>) -> Self {
        let (root, private, owner) = match ipc_dir {
            Some(d) => {
                // The folder's owner names the cell's files: every user of a shared
                // folder derives the same prefix. A folder not made yet will be ours.
                let owner = std::fs::metadata(d).map_or_else(|_| euid(), |m| m.uid());
                (d.to_path_buf(), None, owner)
            }
            None => {
                let uid = euid();
                let private = match std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from) {
                    Some(x) if usable_runtime_dir(&x, uid) => x.join("deltacell"),
                    _ => {
                        // `$TMPDIR` if iceoryx2 can use it as part of a path, else /tmp.
                        let t = std::env::temp_dir();
                        let t = if t.is_absolute()
                            && t.to_str().is_some_and(|t| {
                                t.len() <= 64
                                    && !t.bytes().any(|b| {
                                        b < 32
                                            || matches!(b, b'<' | b'>' | b'"' | b'|' | b'?' | b'*')
                                    })
                            }) {
                            t
                        } else {
                            PathBuf::from("/tmp")
                        };
                        t.join(format!("deltacell-{uid}"))
                    }
                };
                (private.join("iceoryx2"), Some(private), uid)
            }
        };
        let prefix = format!("dc{owner}_{name}_");
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes()).expect("validated cell name");
        let root_text = format!("{}/", root.display().to_string().trim_end_matches('/'));
        config.global.set_root_path(
            &iceoryx2::prelude::Path::new(root_text.as_bytes()).expect("validated ipc_dir"),
        );
        Self {
            name: name.to_string(),
            config,
            buffer,
            root,
            private,
            prefix,
        }
    }

    /// The iceoryx2 prefix of cell `name` in this user's own place: `dc<uid>_<name>_`
    /// (uid: this process's effective user). Shared memory and service files of
    /// different cells, and of different users, never meet. A cell with
    /// `[cell] ipc_dir` has the folder owner's uid instead: [`Cell::prefix`].
    #[must_use]
    pub fn prefix_of(name: &str) -> String {
        format!("dc{}_{name}_", euid())
    }

    /// This cell's iceoryx2 prefix (see [`Cell`]).
    #[must_use]
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// This cell's iceoryx2 root path (see [`Cell`]).
    #[must_use]
    pub fn root_path(&self) -> &Path {
        &self.root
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

    /// The name in `/dev/shm` of the cell's wake-up segment (`<prefix>bells`):
    /// the cell's prefix, so that it is cleaned and isolated with the rest.
    #[must_use]
    pub fn bells_name(&self) -> String {
        format!("{}bells", self.prefix)
    }

    /// Removes the cell's wake-up segment, if it is there.
    ///
    /// # Errors
    /// An I/O error other than its absence.
    pub fn remove_bells(&self) -> Result<bool, CellError> {
        let path = PathBuf::from(SHM_DIR).join(self.bells_name());
        match std::fs::remove_file(&path) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(source) => Err(CellError::Io { path, source }),
        }
    }

    /// Makes sure this process may use the cell's place, before anything starts:
    /// creates this user's folder `0700` (or refuses one that belongs to another
    /// user or has another mode), checks that an `ipc_dir` is a folder it may use,
    /// and lists the cell's nodes as iceoryx2 will.
    ///
    /// # Errors
    /// [`AccessError`]: one line naming the path, its owner and mode, and what to do.
    pub fn check_access(&self) -> Result<(), AccessError> {
        // iceoryx2's event sockets: `<root>/<prefix><node port id>.event`, the id
        // a u128 in decimal (29 to 31 digits seen: up to 32 allowed for).
        let socket = self.config.global.root_path().len() + self.prefix.len() + 32 + 6;
        if socket > MAX_SOCKET_PATH {
            return Err(self.refusal_todo(
                &self.root,
                &format!(
                    "its event sockets would have paths of up to {socket} bytes, more than the {MAX_SOCKET_PATH} of a Unix socket"
                ),
                Some("give the cell a shorter name or set a shorter [cell] ipc_dir"),
            ));
        }
        self.prepare()?;
        // Any other listing error is iceoryx2's to report when a node is created.
        if let Err(NodeListFailure::InsufficientPermissions) =
            Node::<ipc::Service>::list(&self.config, |_| CallbackProgression::Continue)
        {
            return Err(self.diagnose());
        }
        // What iceoryx2 would trip over later (it reports some of it as
        // `InternalError`): a folder it cannot write, a segment it cannot open.
        self.denied().map_or(Ok(()), Err)
    }

    /// A node of this cell, with iceoryx2's own signal handling off (the roles handle
    /// SIGINT/SIGTERM themselves). Prepares the cell's folder first (as
    /// [`Cell::check_access`]) and afterwards restricts to this user what iceoryx2
    /// creates for others too: the `<prefix>…_node.…global_mgmt` segment (`0666` →
    /// `0600`) and, in the user's own place, its folders (`0750` → `0700`).
    ///
    /// # Errors
    /// [`CellError::Access`] for a place this process may not use, iceoryx2's node
    /// creation error otherwise.
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, CellError> {
        self.prepare()?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(name)?)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>();
        let node = match node {
            Ok(node) => node,
            Err(NodeCreationFailure::InsufficientPermissions) => {
                return Err(self.diagnose().into());
            }
            // A folder it may read but not write comes back as `InternalError`.
            Err(e) => {
                return Err(match self.denied() {
                    Some(a) => a.into(),
                    None => e.into(),
                });
            }
        };
        self.restrict();
        Ok(node)
    }

    /// Removes what iceoryx2 leaves of this cell after every node is gone: one
    /// `<prefix>…_node.…global_mgmt` segment in `/dev/shm` per prefix. Does nothing
    /// while any node of the cell, alive or dead, is listed (deleting shared memory
    /// under a live service corrupts it). Returns the number of files removed.
    ///
    /// # Errors
    /// iceoryx2's node listing error, or an I/O error reading `/dev/shm`.
    pub fn remove_leftovers(&self) -> Result<usize, CellError> {
        let mut nodes = 0usize;
        Node::<ipc::Service>::list(&self.config, |_| {
            nodes += 1;
            CallbackProgression::Continue
        })?;
        if nodes > 0 {
            return Ok(0);
        }
        let mut removed = usize::from(self.remove_bells()?);
        for path in self.global_mgmt_segments() {
            std::fs::remove_file(&path).map_err(|source| CellError::Io { path, source })?;
            removed += 1;
        }
        Ok(removed)
    }

    /// The cell's global management segments in `/dev/shm`,
    /// `<prefix><type hash>_node.<version>.global_mgmt` (one per iceoryx2 version
    /// that ran the cell). Exactly this cell's: the hash must follow the prefix, so
    /// cell `a` (`dc0_a_`) does not take cell `a_b`'s (`dc0_a_b_…`).
    fn global_mgmt_segments(&self) -> Vec<PathBuf> {
        let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
            return Vec::new();
        };
        dir.filter_map(Result::ok)
            .filter(|e| {
                let n = e.file_name();
                let n = n.to_string_lossy();
                n.strip_prefix(self.prefix.as_str())
                    .and_then(|rest| rest.split_once("_node."))
                    .is_some_and(|(hash, tail)| {
                        !hash.is_empty()
                            && hash.bytes().all(|b| b.is_ascii_hexdigit())
                            && tail.ends_with(".global_mgmt")
                    })
            })
            .map(|e| e.path())
            .collect()
    }

    /// Creates or checks the folder of the cell's files (cheap: a few `stat`s).
    fn prepare(&self) -> Result<(), AccessError> {
        match &self.private {
            Some(private) => {
                private_dir(private, true).map_err(|(p, why)| self.refusal(&p, &why))?;
                // Made `0700` before iceoryx2 makes them `0750`.
                for d in [
                    self.root.clone(),
                    self.root.join("nodes"),
                    self.root.join("services"),
                ] {
                    private_dir(&d, false).map_err(|(p, why)| self.refusal(&p, &why))?;
                }
                Ok(())
            }
            None => {
                if std::fs::symlink_metadata(&self.root).is_err() {
                    std::fs::DirBuilder::new()
                        .recursive(true)
                        .mode(0o700)
                        .create(&self.root)
                        .map_err(|e| self.refusal(&self.root, &format!("cannot create it: {e}")))?;
                }
                let m = std::fs::metadata(&self.root)
                    .map_err(|e| self.refusal(&self.root, &e.to_string()))?;
                if !m.is_dir() {
                    return Err(self.refusal_todo(
                        &self.root,
                        "not a folder",
                        Some("remove it or set another [cell] ipc_dir"),
                    ));
                }
                if !Who::me().may(&m, Need::All) {
                    return Err(self.refusal(&self.root, "no read-write access"));
                }
                Ok(())
            }
        }
    }

    /// The line for an iceoryx2 `InsufficientPermissions`: the first path of the
    /// cell's this process may not use, or the root path if none is found.
    fn diagnose(&self) -> AccessError {
        self.denied().unwrap_or_else(|| {
            self.refusal(
                &self.root,
                "iceoryx2 reports insufficient permissions below it",
            )
        })
    }

    /// The first path of the cell's this process may not use as iceoryx2 will (its
    /// folders: read, write, enter; its segments in `/dev/shm`: read and write).
    fn denied(&self) -> Option<AccessError> {
        let me = Who::me();
        let mut dirs: Vec<PathBuf> = self.private.iter().cloned().collect();
        dirs.extend([
            self.root.clone(),
            self.root.join("nodes"),
            self.root.join("services"),
        ]);
        for d in &dirs {
            if let Ok(m) = std::fs::metadata(d)
                && !me.may(&m, Need::All)
            {
                return Some(self.refusal(d, "no read-write access"));
            }
        }
        let shm: Vec<PathBuf> = std::fs::read_dir(SHM_DIR)
            .map(|rd| {
                rd.filter_map(Result::ok)
                    .filter(|e| e.file_name().to_string_lossy().starts_with(&self.prefix))
                    .map(|e| e.path())
                    .collect()
            })
            .unwrap_or_default();
        shm.iter().find_map(|f| {
            std::fs::metadata(f)
                .ok()
                .filter(|m| !me.may(m, Need::ReadWrite))
                .map(|_| self.refusal(f, "no read-write access"))
        })
    }

    /// `path` may not be used, and why: the one line, with owner, mode and advice.
    /// A path that does not exist is named with its parent's owner and mode.
    fn refusal(&self, path: &Path, why: &str) -> AccessError {
        self.refusal_todo(path, why, None)
    }

    /// As [`Self::refusal`], with what to do given (`None`: the usual advice).
    fn refusal_todo(&self, path: &Path, why: &str, todo_given: Option<&str>) -> AccessError {
        let meta = std::fs::symlink_metadata(path).ok();
        let owner = meta.as_ref().map(MetadataExt::uid);
        let mode = meta.as_ref().map(|m| m.mode() & 0o7777);
        let me = describe_uid(euid());
        let (found, todo) = match (&meta, path.parent()) {
            (Some(m), _) => (
                format!(
                    "owner {}, mode {:04o}",
                    describe_uid(m.uid()),
                    m.mode() & 0o7777
                ),
                if self.private.is_some() {
                    "remove it or set [cell] ipc_dir".to_string()
                } else {
                    format!(
                        "give {me} access to it (e.g. a shared group and mode 0770) or set another [cell] ipc_dir"
                    )
                },
            ),
            (None, Some(parent)) => {
                let p = std::fs::metadata(parent).map_or_else(
                    |e| format!("{}: {e}", parent.display()),
                    |m| {
                        format!(
                            "{}: owner {}, mode {:04o}",
                            parent.display(),
                            describe_uid(m.uid()),
                            m.mode() & 0o7777
                        )
                    },
                );
                (
                    format!("missing; in {p}"),
                    format!("let {me} create it or set [cell] ipc_dir"),
                )
            }
            (None, None) => ("missing".to_string(), "set [cell] ipc_dir".to_string()),
        };
        let todo = todo_given.map_or(todo, str::to_string);
        AccessError {
            path: path.to_path_buf(),
            owner,
            mode,
            line: format!(
                "cell {:?} cannot use {} ({found}) as {me}: {why}; {todo}",
                self.name,
                path.display(),
            ),
        }
    }

    /// After a node is created: what iceoryx2 made for others too, made this user's.
    /// Best effort (a file another process just removed is no error).
    fn restrict(&self) {
        for seg in self.global_mgmt_segments() {
            restrict_mode(&seg, 0o600);
        }
        if self.private.is_none() {
            return;
        }
        restrict_mode(&self.root, 0o700);
        let nodes = self.root.join("nodes");
        restrict_mode(&nodes, 0o700);
        restrict_mode(&self.root.join("services"), 0o700);
        if let Ok(rd) = std::fs::read_dir(&nodes) {
            for e in rd.filter_map(Result::ok) {
                if e.file_type().is_ok_and(|t| t.is_dir()) {
                    restrict_mode(&e.path(), 0o700);
                }
            }
        }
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
            Topic::Control | Topic::Parameters => Qos {
                publishers: 1,
                subscribers: 6,
                buffer: 16,
            },
        }
    }

    /// A subscriber of `topic`, its service opened as [`Cell::open`] does; the
    /// port keeps the service alive (for a role that never asks who else is on
    /// the topic).
    ///
    /// # Errors
    /// iceoryx2's open/create error, or the subscriber's.
    pub fn subscriber<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        node: &Node<ipc::Service>,
        topic: SampleTopic<T>,
    ) -> Result<iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>, CellError> {
        Ok(self.open(node, topic)?.subscriber_builder().create()?)
    }

    /// Opens (or creates) the publish-subscribe service of `topic` with its QoS.
    ///
    /// # Errors
    /// iceoryx2's open/create error (e.g. a type mismatch with another build).
    pub fn open<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        node: &Node<ipc::Service>,
        topic: SampleTopic<T>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        CellError,
    > {
        let topic = topic.topic;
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

/// Creates `dir` `0700` if missing; else it must be a folder (not a symlink) of
/// this user: with `exact`, of mode `0700` exactly (else refused); without, it is
/// made `0700` (a folder iceoryx2 made `0750` inside the user's own). On refusal:
/// the path and why.
fn private_dir(dir: &Path, exact: bool) -> Result<(), (PathBuf, String)> {
    let uid = euid();
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {
            // The umask may have taken bits off; nothing else can have added any.
            let _ = std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700));
            return Ok(());
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err((dir.to_path_buf(), format!("cannot create it: {e}"))),
    }
    let m = std::fs::symlink_metadata(dir).map_err(|e| (dir.to_path_buf(), e.to_string()))?;
    let must = format!(
        "it must be a folder of {} with mode 0700",
        describe_uid(uid)
    );
    if !m.file_type().is_dir() || m.uid() != uid {
        return Err((dir.to_path_buf(), must));
    }
    if m.mode() & 0o7777 != 0o700 {
        if exact {
            return Err((dir.to_path_buf(), must));
        }
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
            .map_err(|e| (dir.to_path_buf(), format!("cannot make it mode 0700: {e}")))?;
    }
    Ok(())
}

/// Takes every bit beyond `keep` off `path`'s mode, if this user owns it.
fn restrict_mode(path: &Path, keep: u32) {
    if let Ok(m) = std::fs::symlink_metadata(path)
        && m.uid() == euid()
        && !m.file_type().is_symlink()
        && m.mode() & 0o7777 & !keep != 0
    {
        let _ = std::fs::set_permissions(
            path,
            std::fs::Permissions::from_mode(m.mode() & 0o7777 & keep),
        );
    }
}

/// `XDG_RUNTIME_DIR` as the spec wants it: an absolute folder of this user, mode 0700.
fn usable_runtime_dir(dir: &Path, uid: u32) -> bool {
    dir.is_absolute()
        && std::fs::metadata(dir)
            .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.mode() & 0o077 == 0)
}

/// This process's effective uid (`/proc/self/status`; no libc in this crate).
fn euid() -> u32 {
    static EUID: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *EUID.get_or_init(|| Who::me().uid)
}

/// `uid 1000 (alice)`, or `uid 1000` for a uid without a user name.
fn describe_uid(uid: u32) -> String {
    match user_name(uid) {
        Some(n) => format!("uid {uid} ({n})"),
        None => format!("uid {uid}"),
    }
}

/// The user name of `uid` from `/etc/passwd`.
fn user_name(uid: u32) -> Option<String> {
    let text = std::fs::read_to_string("/etc/passwd").ok()?;
    text.lines().find_map(|l| {
        let mut f = l.split(':');
        let name = f.next()?;
        let id: u32 = f.nth(1)?.parse().ok()?;
        (id == uid && !name.is_empty()).then(|| name.to_string())
    })
}

/// What access a path needs.
#[derive(Clone, Copy)]
enum Need {
    /// A folder to list, enter and create in.
    All,
    /// A file to open for reading and writing.
    ReadWrite,
}

/// This process's credentials, as the kernel checks them.
struct Who {
    uid: u32,
    gids: Vec<u32>,
}

impl Who {
    /// From `/proc/self/status` (effective uid, effective and supplementary gids).
    fn me() -> Self {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        let field = |key: &str| -> Vec<u32> {
            status
                .lines()
                .find_map(|l| l.strip_prefix(key))
                .map(|v| {
                    v.split_whitespace()
                        .filter_map(|x| x.parse().ok())
                        .collect()
                })
                .unwrap_or_default()
        };
        let uid = field("Uid:").get(1).copied().unwrap_or(u32::MAX);
        let mut gids: Vec<u32> = field("Gid:").get(1).copied().into_iter().collect();
        gids.extend(field("Groups:"));
        Self { uid, gids }
    }

    /// Whether the permission bits of `m` grant `need` to this process (root: always).
    fn may(&self, m: &std::fs::Metadata, need: Need) -> bool {
        if self.uid == 0 {
            return true;
        }
        let bits = if m.uid() == self.uid {
            (m.mode() >> 6) & 7
        } else if self.gids.contains(&m.gid()) {
            (m.mode() >> 3) & 7
        } else {
            m.mode() & 7
        };
        let want = match need {
            Need::All => 7,
            Need::ReadWrite => 6,
        };
        bits & want == want
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch folder of this test process, removed by the caller.
    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dcmsgs-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn prefix_and_root_path_come_from_user_and_ipc_dir() {
        let uid = euid();
        assert_eq!(Cell::prefix_of("case1"), format!("dc{uid}_case1_"));
        let own = Cell::with_ipc_dir("case1", 16, None);
        assert_eq!(own.prefix(), format!("dc{uid}_case1_"));
        assert!(own.root_path().ends_with("iceoryx2"));
        let d = scratch("root");
        let c = Cell::with_ipc_dir("case1", 16, Some(&d));
        assert_eq!(c.root_path(), d.as_path());
        assert_eq!(
            c.config().global.root_path().as_str(),
            format!("{}/", d.display())
        );
        // Missing: made (0700), then usable.
        c.check_access().unwrap();
        let m = std::fs::metadata(&d).unwrap();
        assert!(m.is_dir() && m.mode() & 0o7777 == 0o700);
        std::fs::remove_dir_all(&d).unwrap();
        // A file is refused in one line naming it.
        std::fs::write(&d, "").unwrap();
        let e = c.check_access().unwrap_err();
        let line = e.to_string();
        assert_eq!(e.path, d);
        assert!(line.contains(&d.display().to_string()) && line.contains("not a folder"));
        assert!(line.contains(&format!("owner uid {uid}")) && line.contains("mode 0"));
        assert!(!line.contains('\n'));
        std::fs::remove_file(&d).unwrap();
    }

    #[test]
    fn leftovers_are_exactly_the_cells_own_segment() {
        let d = scratch("left");
        let name = format!("u{}", std::process::id());
        let c = Cell::with_ipc_dir(&name, 16, Some(&d));
        let own = format!("{}0123abcd_node.0_10_0.global_mgmt", c.prefix());
        // Cell `<name>_x`'s, which starts with this cell's prefix too.
        let other = format!("{}x_0123abcd_node.0_10_0.global_mgmt", c.prefix());
        for f in [&own, &other] {
            std::fs::write(Path::new(SHM_DIR).join(f), [0u8; 16]).unwrap();
        }
        c.check_access().unwrap();
        assert_eq!(c.remove_leftovers().unwrap(), 1);
        assert!(!Path::new(SHM_DIR).join(&own).exists());
        assert!(Path::new(SHM_DIR).join(&other).exists());
        std::fs::remove_file(Path::new(SHM_DIR).join(&other)).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }
}

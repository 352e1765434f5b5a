//! [`RosNode`]: the handle a HEAD node is written against.

use std::{
    future::Future,
    sync::{
        atomic::{AtomicUsize, Ordering},
        Arc, Mutex,
    },
};

use anyhow::{anyhow, Context as _};
use futures::{FutureExt, StreamExt};
use msgs::{
    diagnostic_msgs::msg::DiagnosticStatus, head_msgs::msg::LockstepAck,
    rosgraph_msgs::msg::Clock as ClockMsg,
};
use ros2_client::{
    action::{ActionClientQosPolicies, ActionServerQosPolicies},
    ActionTypeName, Context, Name, Node, NodeName, NodeOptions, ParameterValue, QosProfile, Server,
    ServiceMapping, ServiceTypeName, Subscription,
};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::{
    args::{self, ArgsError, RemapRule},
    context::NetworkConfig,
    drops::{DropCounters, SubscriptionDrops},
    lockstep::{self, Lockstep, LOCKSTEP, LOCKSTEP_DEADLINE_S, LOCKSTEP_OFFSET_S},
    logging,
    param_services::{ParamServices, ParamStore},
    params::{self, Declarations, FromParameterValue, ParamDecl, ParamError, ParamsFile},
    qos,
    shutdown::{self, Shutdown},
    time::{Clock, Rate},
    topic_type,
};

/// Exit status for a bad command line or parameter (what argparse-style tools use).
pub const EXIT_USAGE: i32 = 2;
/// Exit status when the node could not start for another reason (DDS, files).
pub const EXIT_FAILURE: i32 = 1;

/// The name of the parameter every node declares for simulated time.
pub const USE_SIM_TIME: &str = "use_sim_time";

/// The service mapping of rmw_cyclonedds_cpp: the request id travels in the payload
/// (README, "Services"). Used for every service and action this runtime creates.
pub const SERVICE_MAPPING: ServiceMapping = ServiceMapping::Cyclone;

/// Why a node could not start.
#[derive(Debug, Error)]
pub enum InitError {
    #[error(transparent)]
    Args(#[from] ArgsError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("{0:#}")]
    Runtime(anyhow::Error),
}

impl InitError {
    /// The process exit status this error calls for.
    pub fn exit_code(&self) -> i32 {
        match self {
            Self::Args(_) | Self::Param(_) => EXIT_USAGE,
            Self::Runtime(_) => EXIT_FAILURE,
        }
    }
}

/// A message type as ros2-client's service and action APIs want it (they require their own
/// `Message` trait, which the generated types cannot implement here). Serializes exactly as
/// the wrapped value.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Wire<T>(pub T);

impl<T: Serialize> Serialize for Wire<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Wire<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        T::deserialize(d).map(Wire)
    }
}

impl<T: msgs::RosMessage> ros2_client::Message for Wire<T> {}

/// A service server of this runtime (Cyclone mapping).
pub type ServiceServer<Req, Resp> = Server<Wire<Req>, Wire<Resp>>;
/// A service client of this runtime (Cyclone mapping).
pub type ServiceClient<Req, Resp> = ros2_client::Client<Wire<Req>, Wire<Resp>>;
/// An action server of this runtime.
pub type ActionServer<G, R, F> = ros2_client::ActionServer<Wire<G>, Wire<R>, Wire<F>>;
/// An action client of this runtime.
pub type ActionClient<G, R, F> = ros2_client::ActionClient<Wire<G>, Wire<R>, Wire<F>>;

/// `pkg/action/Name` of a goal type `Name_Goal`.
fn action_type_of<G: msgs::RosMessage>() -> anyhow::Result<ActionTypeName> {
    let base = G::NAME
        .strip_suffix("_Goal")
        .ok_or_else(|| anyhow!("{} is not an action goal type", G::TYPE_NAME))?;
    Ok(ActionTypeName::new(G::PACKAGE, base))
}

/// `pkg/srv/Name` of a request type `Name_Request`.
fn service_type_of<Req: msgs::RosMessage>() -> anyhow::Result<ServiceTypeName> {
    let base = Req::NAME.strip_suffix("_Request").ok_or_else(|| {
        anyhow!(
            "{} is not a service request type (its name does not end in _Request)",
            Req::TYPE_NAME
        )
    })?;
    Ok(ServiceTypeName::new(Req::PACKAGE, base))
}

/// QoS of services, rmw's `rmw_qos_profile_services_default`: reliable, volatile, keep last 10.
pub fn service_qos() -> QosProfile {
    const SERVICE_DEPTH: usize = 10;
    qos::reliable().history(ros2_client::qos::History::KeepLast {
        depth: SERVICE_DEPTH,
    })
}

/// A running ROS 2 node: the final name and namespace, its parameters, its clock, its
/// shutdown state and its drop counters; creates entities with names resolved and remapped.
pub struct RosNode {
    // Fields drop in this order: the tasks holding DDS readers/writers go before the node and
    // the context, so the participant outlives its entities.
    /// Keeps the /clock reader alive.
    clock_task: Option<smol::Task<()>>,
    /// Answers `ros2 param` (cancelled in `Drop`).
    param_task: Option<smol::Task<()>>,
    /// The lockstep acknowledgement writer, when `lockstep` is on.
    lockstep: Option<Arc<Lockstep>>,
    /// Rates made so far (a rate's default lockstep loop name is its number).
    rates_made: AtomicUsize,
    node: Node,
    context: Context,
    code_name: String,
    name: String,
    namespace: String,
    remaps: Vec<RemapRule>,
    store: Arc<ParamStore>,
    app_args: Vec<String>,
    clock: Clock,
    shutdown: Shutdown,
    drops: DropCounters,
    on_shutdown: Mutex<Vec<Box<dyn FnOnce() + Send>>>,
}

/// What [`RosNode::try_init_with`] needs besides the declarations.
pub struct InitOptions {
    /// The name the code gives the node (before `__node` remapping).
    pub name: String,
    /// The namespace the code gives the node (before `__ns`), normally `/`.
    pub namespace: String,
    /// Command-line arguments without the program name.
    pub args: Vec<String>,
    /// ROS_DOMAIN_ID and localhost-only discovery.
    pub network: NetworkConfig,
    /// Install SIGINT/SIGTERM handlers (false in tests that create several nodes).
    pub handle_signals: bool,
    /// Install the process logger (false when the host program has its own).
    pub install_logger: bool,
}

impl InitOptions {
    /// Options from the process: `std::env::args`, the ROS environment variables.
    pub fn from_process(name: &str) -> Result<Self, InitError> {
        Ok(Self {
            name: name.to_owned(),
            namespace: "/".to_owned(),
            args: std::env::args().skip(1).collect(),
            network: NetworkConfig::from_env().map_err(InitError::Runtime)?,
            handle_signals: true,
            install_logger: true,
        })
    }
}

impl RosNode {
    /// Start a node named `name` from the process's arguments and environment, declaring its
    /// parameters with `declare`. On a bad argument or parameter this prints one line
    /// (`error: parameter 'rate_hz' = -3 is out of range [1, 1000]`) and exits with code 2;
    /// other start failures exit with code 1.
    pub fn init(name: &str, declare: impl FnOnce(&mut Declarations)) -> Self {
        let result = InitOptions::from_process(name).and_then(|o| Self::try_init_with(o, declare));
        match result {
            Ok(node) => node,
            Err(e) => {
                eprintln!("error: {e}");
                std::process::exit(e.exit_code());
            }
        }
    }

    /// [`Self::init`] without exiting: returns the error instead.
    pub fn try_init_with(
        options: InitOptions,
        declare: impl FnOnce(&mut Declarations),
    ) -> Result<Self, InitError> {
        let parsed = args::parse(options.args)?;
        let ros_args = parsed.ros;
        let (name, namespace) =
            args::resolve_node_identity(&ros_args.remaps, &options.name, &options.namespace)?;
        let fqn = crate::names::join(&namespace, &name);

        if options.install_logger {
            let logger = logging::logger_name(&name, &namespace);
            let level = ros_args
                .logger_levels
                .iter()
                .rfind(|(l, _)| *l == logger || *l == name)
                .map(|(_, lvl)| *lvl)
                .or(ros_args.log_level)
                .unwrap_or(log::LevelFilter::Info);
            logging::install(&logger, level, ros_args.stdout_logs);
        }
        if let Some(enclave) = &ros_args.enclave {
            log::info!("enclave '{enclave}' ignored: this runtime does not use DDS security");
        }

        let mut declarations = Declarations::default();
        declare(&mut declarations);
        if !declarations.list().iter().any(|d| d.name == USE_SIM_TIME) {
            // Read-only: the /clock subscription is made at start, so a later change could
            // not take effect; say so instead of accepting it silently.
            declarations
                .bool(USE_SIM_TIME, false)
                .description(
                    "Take time from /clock (rosgraph_msgs/Clock) instead of the system clock; \
                     set at start (-p use_sim_time:=true or a params file)",
                )
                .read_only();
        }
        if !declarations.list().iter().any(|d| d.name == LOCKSTEP) {
            declarations
                .bool(LOCKSTEP, false)
                .description(
                    "Report each loop's progress on /lockstep/ack so a lockstep simulator waits \
                     for this node (needs use_sim_time; tests/sim/README.md)",
                )
                .read_only();
            declarations
                .double(LOCKSTEP_DEADLINE_S, 0.0)
                .range(0.0, lockstep::MAX_DEADLINE_S)
                .description(
                    "Lockstep: simulated seconds the simulator may run past one of this node's \
                     deadlines before it waits for the node",
                )
                .read_only();
            declarations
                .double(LOCKSTEP_OFFSET_S, 0.0)
                .range(0.0, lockstep::MAX_OFFSET_S)
                .description(
                    "Lockstep: simulated seconds this node's ticks are shifted by, so that a loop \
                     never ticks at the same instant as a loop it takes messages from",
                )
                .read_only();
        }
        let files = ros_args
            .params_files
            .iter()
            .map(|p| ParamsFile::load(p))
            .collect::<Result<Vec<_>, _>>()?;
        let node_names = [options.name.as_str(), name.as_str()];
        let resolved = params::resolve(
            declarations.list(),
            &files,
            &ros_args.param_overrides,
            &fqn,
            &node_names,
        )?;
        for w in &resolved.warnings {
            log::warn!("{w}");
        }
        let decls = Arc::new(declarations.decls);

        // Handlers before the DDS start, so an early Ctrl-C also ends the node cleanly.
        let shutdown = if options.handle_signals {
            shutdown::process_shutdown().map_err(InitError::Runtime)?
        } else {
            Shutdown::new()
        };
        let context = options
            .network
            .create_context()
            .map_err(InitError::Runtime)?;
        let node_options = node_options(ros_args.rosout_logs);
        let node_name = NodeName::new(&namespace, &name)
            .map_err(|e| InitError::Runtime(anyhow!("node name {fqn}: {e:?}")))?;
        let mut node = context
            .new_node(node_name, node_options)
            .map_err(|e| InitError::Runtime(anyhow!("cannot create node {fqn}: {e}")))?;
        if ros_args.rosout_logs && options.install_logger {
            logging::attach_rosout(node.logging_handle());
        }
        let store = Arc::new(ParamStore::new(Arc::clone(&decls), resolved.values.clone()));
        let services = ParamServices::new(&mut node, &context, Arc::clone(&store))
            .map_err(InitError::Runtime)?;
        let param_task = smol::spawn(services.serve());
        let mut this = Self {
            node,
            context,
            code_name: options.name,
            name,
            namespace,
            remaps: ros_args.remaps,
            store,
            param_task: Some(param_task),
            app_args: parsed.app_args,
            clock: Clock::system(),
            shutdown,
            drops: DropCounters::new(),
            on_shutdown: Mutex::new(Vec::new()),
            clock_task: None,
            lockstep: None,
            rates_made: AtomicUsize::new(0),
        };
        let use_sim_time = matches!(
            resolved.values.get(USE_SIM_TIME),
            Some(ParameterValue::Boolean(true))
        );
        let in_lockstep = matches!(
            resolved.values.get(LOCKSTEP),
            Some(ParameterValue::Boolean(true))
        );
        if in_lockstep && !use_sim_time {
            return Err(InitError::Param(ParamError::Invalid {
                name: LOCKSTEP.into(),
                reason: "lockstep follows a simulator's /clock: it needs use_sim_time:=true".into(),
            }));
        }
        if use_sim_time {
            this.start_sim_clock().map_err(InitError::Runtime)?;
        }
        if in_lockstep {
            let double = |name: &str| match resolved.values.get(name) {
                Some(ParameterValue::Double(d)) => *d,
                _ => 0.0,
            };
            let (deadline_s, offset_s) = (double(LOCKSTEP_DEADLINE_S), double(LOCKSTEP_OFFSET_S));
            let publisher = this
                .create_publisher::<LockstepAck>(lockstep::ACK_TOPIC, lockstep::ack_qos())
                .map_err(InitError::Runtime)?;
            this.lockstep = Some(Arc::new(Lockstep::new(
                publisher.into_inner(),
                this.fully_qualified_name(),
                deadline_s,
                offset_s,
            )));
            log::info!(
                "lockstep: acknowledging each loop on {}",
                lockstep::ACK_TOPIC
            );
        }
        log::debug!("node {} started", this.fully_qualified_name());
        Ok(this)
    }

    /// Start ros2-client's background spinner, which tracks matched readers and writers and
    /// `ros_discovery_info`: needed for `Client::wait_for_service`,
    /// `Publisher::wait_for_subscription`, `Node::status_receiver` and the like. Off by
    /// default because the spinner also subscribes `/clock` with the type
    /// `builtin_interfaces/msg/Time` (a ros2-client quirk), which shows up as a second type
    /// on `/clock` in `ros2 topic list -t`; this runtime's sim time uses rosgraph_msgs/Clock.
    pub fn start_spinner(&mut self) -> anyhow::Result<()> {
        if self.node.have_spinner() {
            return Ok(());
        }
        let spinner = self
            .node
            .spinner()
            .map_err(|e| anyhow!("cannot start the node's spinner: {e}"))?;
        smol::spawn(async move {
            if let Err(e) = spinner.spin().await {
                log::error!("node spinner (graph events) stopped: {e}");
            }
        })
        .detach();
        Ok(())
    }

    fn start_sim_clock(&mut self) -> anyhow::Result<()> {
        // rclcpp's ClockQoS: best effort, keep last 1 (a best-effort reader also matches a
        // reliable /clock writer).
        let sub = self.create_subscription::<ClockMsg>("/clock", qos::sensor(1))?;
        self.clock.set_use_sim_time(true);
        let clock = self.clock.clone();
        self.clock_task = Some(smol::spawn(async move {
            let stream = sub.async_stream();
            futures::pin_mut!(stream);
            while let Some(sample) = stream.next().await {
                match sample {
                    Ok((msg, _info)) => clock.update_sim_time(msg.clock),
                    Err(e) => log::warn!("bad /clock sample: {e}"),
                }
            }
        }));
        Ok(())
    }

    /// The node's final (remapped) name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The node's final namespace (`/` or `/a/b`).
    pub fn namespace(&self) -> &str {
        &self.namespace
    }
    pub fn fully_qualified_name(&self) -> String {
        crate::names::join(&self.namespace, &self.name)
    }
    /// Arguments that were not ROS arguments, for the node's own use.
    pub fn app_args(&self) -> &[String] {
        &self.app_args
    }
    /// The ros2-client node, for anything this handle does not wrap.
    pub fn ros_node(&self) -> &Node {
        &self.node
    }
    pub fn ros_node_mut(&mut self) -> &mut Node {
        &mut self.node
    }
    pub fn context(&self) -> &Context {
        &self.context
    }

    /// Fully qualified name of `name` as this node uses it: expanded (relative, `~/`), then
    /// remapped.
    pub fn resolve_name(&self, name: &str) -> anyhow::Result<String> {
        let node_names = [self.code_name.as_str(), self.name.as_str()];
        args::resolve_topic_name(&self.remaps, name, &self.name, &self.namespace, &node_names)
            .map_err(|e| anyhow!("{e}"))
    }

    /// The QoS a topic really gets: `qos`, except that in lockstep best effort becomes reliable
    /// ([`crate::qos::for_lockstep`]).
    fn effective_qos(&self, qos: QosProfile) -> QosProfile {
        match self.lockstep {
            Some(_) => crate::qos::for_lockstep(qos),
            None => qos,
        }
    }

    fn ros_name(&self, name: &str) -> anyhow::Result<(String, Name)> {
        let resolved = self.resolve_name(name)?;
        let parsed =
            Name::parse(&resolved).map_err(|e| anyhow!("name {resolved} rejected: {e:?}"))?;
        Ok((resolved, parsed))
    }

    /// A publisher of `T` on `topic` (resolved and remapped), QoS usually from [`qos`].
    pub fn create_publisher<T: msgs::RosMessage>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> anyhow::Result<crate::publisher::Publisher<T>> {
        let qos = self.effective_qos(qos);
        let (resolved, name) = self.ros_name(topic)?;
        let t = self
            .node
            .create_topic(&name, topic_type::<T>(), &qos)
            .with_context(|| format!("cannot create topic {resolved}"))?;
        let inner = self
            .node
            .create_publisher(&t, Some(qos))
            .with_context(|| format!("cannot create a publisher on {resolved}"))?;
        Ok(crate::publisher::Publisher::new(
            inner,
            &resolved,
            self.lockstep.clone(),
        ))
    }

    /// In lockstep, acknowledges the samples of `topic` the node takes in (see
    /// [`crate::publisher::Receipt`]); does nothing otherwise.
    pub fn lockstep_receipt(&self, topic: &str) -> anyhow::Result<crate::publisher::Receipt> {
        let resolved = self.resolve_name(topic)?;
        Ok(crate::publisher::Receipt::new(
            &resolved,
            self.lockstep.clone(),
        ))
    }

    /// A subscription to `T` on `topic` (resolved and remapped).
    pub fn create_subscription<T: msgs::RosMessage>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> anyhow::Result<Subscription<T>> {
        let qos = self.effective_qos(qos);
        let (resolved, name) = self.ros_name(topic)?;
        let t = self
            .node
            .create_topic(&name, topic_type::<T>(), &qos)
            .with_context(|| format!("cannot create topic {resolved}"))?;
        self.node
            .create_subscription(&t, Some(qos))
            .with_context(|| format!("cannot subscribe to {resolved}"))
    }

    /// A subscription plus the drop counter of its topic (see [`crate::drops`]).
    pub fn create_checked_subscription<T: msgs::RosMessage>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> anyhow::Result<(Subscription<T>, SubscriptionDrops)> {
        let resolved = self.resolve_name(topic)?;
        let sub = self.create_subscription(topic, qos)?;
        Ok((sub, self.drops.for_topic(&resolved)))
    }

    /// A service server for `Req`/`Resp` (e.g. `TriggerRequest`, `TriggerResponse`) on `name`,
    /// with the Cyclone DDS mapping.
    pub fn create_service<Req: msgs::RosMessage, Resp: msgs::RosMessage>(
        &mut self,
        name: &str,
    ) -> anyhow::Result<ServiceServer<Req, Resp>> {
        let (resolved, ros_name) = self.ros_name(name)?;
        let ty = service_type_of::<Req>()?;
        self.node
            .create_server(
                SERVICE_MAPPING,
                &ros_name,
                &ty,
                service_qos(),
                service_qos(),
            )
            .with_context(|| format!("cannot create service {resolved}"))
    }

    /// A service client, with the Cyclone DDS mapping.
    pub fn create_client<Req: msgs::RosMessage, Resp: msgs::RosMessage>(
        &mut self,
        name: &str,
    ) -> anyhow::Result<ServiceClient<Req, Resp>> {
        let (resolved, ros_name) = self.ros_name(name)?;
        let ty = service_type_of::<Req>()?;
        self.node
            .create_client(
                SERVICE_MAPPING,
                &ros_name,
                &ty,
                service_qos(),
                service_qos(),
            )
            .with_context(|| format!("cannot create a client of {resolved}"))
    }

    /// An action server for goal/result/feedback types `G`/`R`/`F` of action `pkg/action/Name`
    /// (e.g. `DeliverGoal`, `DeliverResult`, `DeliverFeedback`).
    pub fn create_action_server<G, R, F>(
        &mut self,
        name: &str,
    ) -> anyhow::Result<ActionServer<G, R, F>>
    where
        G: msgs::RosMessage,
        R: msgs::RosMessage,
        F: msgs::RosMessage,
    {
        let (resolved, ros_name) = self.ros_name(name)?;
        let ty = action_type_of::<G>()?;
        // rcl_action defaults: services reliable; feedback reliable volatile; status latched.
        let qos_policies = ActionServerQosPolicies {
            goal_service: service_qos(),
            result_service: service_qos(),
            cancel_service: service_qos(),
            feedback_publisher: service_qos(),
            status_publisher: qos::latched(),
        };
        self.node
            .create_action_server(SERVICE_MAPPING, &ros_name, &ty, qos_policies)
            .with_context(|| format!("cannot create action server {resolved}"))
    }

    /// An action server that answers every result request (see [`crate::action`]); prefer it
    /// to [`Self::create_action_server`].
    pub fn create_goal_server<G, R, F>(
        &mut self,
        name: &str,
    ) -> anyhow::Result<crate::action::GoalServer<G, R, F>>
    where
        G: msgs::RosMessage,
        R: msgs::RosMessage + Default,
        F: msgs::RosMessage,
    {
        let inner = self.create_action_server::<G, R, F>(name)?;
        Ok(crate::action::GoalServer::new(inner, self.clock().clone()))
    }

    /// An action client (goal/result/feedback types as for [`Self::create_action_server`]).
    pub fn create_action_client<G, R, F>(
        &mut self,
        name: &str,
    ) -> anyhow::Result<ActionClient<G, R, F>>
    where
        G: msgs::RosMessage,
        R: msgs::RosMessage,
        F: msgs::RosMessage,
    {
        let (resolved, ros_name) = self.ros_name(name)?;
        let ty = action_type_of::<G>()?;
        let qos_policies = ActionClientQosPolicies {
            goal_service: service_qos(),
            result_service: service_qos(),
            cancel_service: service_qos(),
            feedback_subscription: service_qos(),
            status_subscription: qos::latched(),
        };
        self.node
            .create_action_client(SERVICE_MAPPING, &ros_name, &ty, qos_policies)
            .with_context(|| format!("cannot create action client {resolved}"))
    }

    /// The current value of a declared parameter (follows `ros2 param set`).
    pub fn param<T: FromParameterValue>(&self, name: &str) -> anyhow::Result<T> {
        let value = self
            .store
            .get(name)
            .ok_or_else(|| anyhow!("parameter '{name}' is not declared by this node"))?;
        T::from_value(&value).ok_or_else(|| {
            anyhow!(
                "parameter '{name}' is {}, not {}",
                params::DisplayValue(value.clone()),
                T::TYPE.ros_name()
            )
        })
    }

    /// The node's declarations (for introspection and the README of a node).
    pub fn declarations(&self) -> &[ParamDecl] {
        self.store.decls()
    }

    /// Set a declared parameter from the node itself (same validation as `ros2 param set`).
    pub fn set_param(&self, name: &str, value: ParameterValue) -> anyhow::Result<()> {
        self.store
            .set(name, value)
            .map(|_| ())
            .map_err(|e| anyhow!(e))
    }

    pub fn clock(&self) -> &Clock {
        &self.clock
    }
    /// Now, in system time or `/clock` time when `use_sim_time` is true.
    pub fn now(&self) -> msgs::builtin_interfaces::msg::Time {
        self.clock.now()
    }
    /// A loop rate at `hz` on the node's clock that ends at shutdown. In lockstep it reports
    /// each tick as loop `rate<N>` (the node's N-th rate); [`Self::named_rate`] names it.
    pub fn rate(&self, hz: f64) -> Rate {
        let n = self.rates_made.load(Ordering::Relaxed);
        self.named_rate(&format!("rate{n}"), hz)
    }

    /// [`Self::rate`] with the loop's name for lockstep acknowledgements.
    pub fn named_rate(&self, loop_name: &str, hz: f64) -> Rate {
        self.rates_made.fetch_add(1, Ordering::Relaxed);
        let rate = Rate::new(self.clock.clone(), self.shutdown.clone(), hz);
        match &self.lockstep {
            Some(l) => rate.with_lockstep(Arc::clone(l), loop_name),
            None => rate,
        }
    }

    /// The lockstep link when `lockstep` is on: event loops report their answers through it.
    pub fn lockstep(&self) -> Option<Arc<Lockstep>> {
        self.lockstep.clone()
    }

    pub fn shutdown(&self) -> &Shutdown {
        &self.shutdown
    }
    /// False once SIGINT/SIGTERM arrived (or [`Shutdown::request`] was called).
    pub fn ok(&self) -> bool {
        !self.shutdown.is_requested()
    }
    /// Run `action` when the node stops (after the main future ends or a signal arrives),
    /// e.g. to command a safe state. Actions run in the order they were added.
    pub fn on_shutdown(&self, action: impl FnOnce() + Send + 'static) {
        if let Ok(mut hooks) = self.on_shutdown.lock() {
            hooks.push(Box::new(action));
        }
    }

    pub fn drops(&self) -> &DropCounters {
        &self.drops
    }
    /// The drop counters as one DiagnosticStatus named after the node.
    pub fn drop_status(&self) -> DiagnosticStatus {
        self.drops.to_status(
            &format!("{}: dropped messages", self.fully_qualified_name()),
            &self.fully_qualified_name(),
        )
    }

    /// Drive `main` until it finishes or shutdown is requested, then run the shutdown
    /// actions. Returns `main`'s error, if any (`Ok` on a signal).
    pub fn run<F>(&self, main: F) -> anyhow::Result<()>
    where
        F: Future<Output = anyhow::Result<()>>,
    {
        let result = smol::block_on(async {
            futures::select! {
                r = main.fuse() => r,
                _ = self.shutdown.wait().fuse() => Ok(()),
            }
        });
        self.run_shutdown_actions();
        result
    }

    fn run_shutdown_actions(&self) {
        let hooks: Vec<_> = self
            .on_shutdown
            .lock()
            .map(|mut h| std::mem::take(&mut *h))
            .unwrap_or_default();
        for hook in hooks {
            hook();
        }
        logging::detach_rosout();
    }
}

impl Drop for RosNode {
    fn drop(&mut self) {
        // A dropped smol Task is cancelled later on an executor thread, which could free its
        // DDS readers/writers after the participant. Wait for the cancellation here instead.
        let tasks: Vec<_> = [self.param_task.take(), self.clock_task.take()]
            .into_iter()
            .flatten()
            .collect();
        smol::block_on(async {
            for t in tasks {
                t.cancel().await;
            }
        });
    }
}

/// NodeOptions: rosout as asked; ros2-client's own parameter services off, because they use
/// the Enhanced service mapping (eProsima) and bare descriptors; [`ParamServices`] replaces them.
fn node_options(rosout: bool) -> NodeOptions {
    NodeOptions::new()
        .enable_rosout(rosout)
        .start_parameter_services(false)
}

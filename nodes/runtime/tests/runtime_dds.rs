//! DDS integration tests of the runtime in one process: parameter services as `ros2 param`
//! calls them, a service round trip on the Cyclone mapping, and sim time from /clock.
//! Each test has its own ROS_DOMAIN_ID and localhost-only discovery; the project's test
//! command runs them inside a private network namespace.

use std::time::{Duration, Instant};

use futures::FutureExt;
use msgs::{
    rosgraph_msgs::msg::Clock as ClockMsg,
    std_srvs::srv::{TriggerRequest, TriggerResponse},
};
use node_runtime::{
    node::SERVICE_MAPPING,
    qos,
    ros2_client::{
        parameters::raw,
        rcl_interfaces::{
            DescribeParametersRequest, DescribeParametersResponse, GetParametersRequest,
            GetParametersResponse, ListParametersRequest, ListParametersResponse,
            SetParametersRequest, SetParametersResponse,
        },
        Client, Message, Name, ParameterValue, ServiceTypeName,
    },
    Declarations, InitOptions, NetworkConfig, RosNode, Wire,
};

const TIMEOUT: Duration = Duration::from_secs(20);
/// One test's participants at a time: run in parallel threads, the action round trip lost its
/// result request or reply in 3 of 15 runs on this 2-core machine.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
/// How long the action client waits for a result before it asks again.
const RESULT_RETRY: Duration = Duration::from_secs(4);

fn start(
    name: &str,
    domain: u16,
    args: &[&str],
    declare: impl FnOnce(&mut Declarations),
) -> RosNode {
    RosNode::try_init_with(
        InitOptions {
            name: name.into(),
            namespace: "/".into(),
            args: args.iter().map(|s| s.to_string()).collect(),
            network: NetworkConfig {
                domain_id: domain,
                localhost_only: true,
            },
            handle_signals: false,
            install_logger: true,
        },
        declare,
    )
    .map(|mut node| {
        node.start_spinner().expect("spinner");
        node
    })
    .unwrap_or_else(|e| panic!("node {name} did not start: {e}"))
}

/// Call a service with a bounded wait for the server and the reply.
fn call<Req, Resp>(node: &RosNode, client: &Client<Req, Resp>, req: Req) -> Resp
where
    Req: Message + Clone + 'static,
    Resp: Message + 'static,
{
    smol::block_on(async {
        // The matching event wait_for_service listens for has been seen to go missing on a loaded
        // machine although the service answers: wait for it a bounded time, then let the calls decide.
        futures::select! {
            _ = client.wait_for_service(node.ros_node()).fuse() => {}
            _ = smol::Timer::after(TIMEOUT / 2).fuse() => {}
        }
        // A request sent right after matching can still race the reply reader's match on
        // the server side: retry a few times.
        for _ in 0..15 {
            futures::select! {
                r = client.async_call_service(req.clone()).fuse() => {
                    return r.unwrap_or_else(|e| panic!("call failed: {e:?}"));
                }
                _ = smol::Timer::after(Duration::from_secs(2)).fuse() => {}
            }
        }
        panic!("no reply");
    })
}

fn param_client<Req, Resp>(
    node: &mut RosNode,
    target: &str,
    service: &str,
    ty: &str,
) -> Client<Req, Resp>
where
    Req: Message + Clone + 'static,
    Resp: Message + 'static,
{
    node.ros_node_mut()
        .create_client(
            SERVICE_MAPPING,
            &Name::parse(&format!("{target}/{service}")).unwrap(),
            &ServiceTypeName::new("rcl_interfaces", ty),
            node_runtime::node::service_qos(),
            node_runtime::node::service_qos(),
        )
        .unwrap()
}

#[test]
fn parameter_services_answer_like_ros2_param() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let domain = 1;
    let target = start(
        "param_target",
        domain,
        &["--ros-args", "-r", "__ns:=/t", "-p", "rate_hz:=20"],
        |p| {
            p.double("rate_hz", 10.0)
                .range(1.0, 1000.0)
                .description("publish rate");
            p.string("mode", "a").choices(&["a", "b"]);
            p.int("fixed", 7).read_only();
        },
    );
    let mut cli = start("param_cli", domain, &[], |_| {});
    let fqn = "/t/param_target";

    let get = param_client::<GetParametersRequest, GetParametersResponse>(
        &mut cli,
        fqn,
        "get_parameters",
        "GetParameters",
    );
    let r = call(
        &cli,
        &get,
        GetParametersRequest {
            names: vec!["rate_hz".into(), "nope".into()],
        },
    );
    assert_eq!(
        ParameterValue::from(r.values[0].clone()),
        ParameterValue::Double(20.0)
    );
    assert_eq!(r.values[1].ptype, raw::ParameterType::NOT_SET);

    let list = param_client::<ListParametersRequest, ListParametersResponse>(
        &mut cli,
        fqn,
        "list_parameters",
        "ListParameters",
    );
    let r = call(
        &cli,
        &list,
        ListParametersRequest {
            prefixes: vec![],
            depth: 0,
        },
    );
    let mut names = r.result.names;
    names.sort();
    assert_eq!(
        names,
        [
            "fixed",
            "lockstep",
            "lockstep_deadline_s",
            "lockstep_offset_s",
            "mode",
            "rate_hz",
            "use_sim_time"
        ]
    );

    let describe = param_client::<DescribeParametersRequest, DescribeParametersResponse>(
        &mut cli,
        fqn,
        "describe_parameters",
        "DescribeParameters",
    );
    let r = call(
        &cli,
        &describe,
        DescribeParametersRequest {
            names: vec!["rate_hz".into(), "fixed".into()],
        },
    );
    assert_eq!(r.values[0].description, "publish rate");
    assert_eq!(r.values[0].floating_point_range[0].from_value, 1.0);
    assert_eq!(r.values[0].floating_point_range[0].to_value, 1000.0);
    assert!(r.values[1].read_only);

    let set = param_client::<SetParametersRequest, SetParametersResponse>(
        &mut cli,
        fqn,
        "set_parameters",
        "SetParameters",
    );
    let p = |name: &str, v: ParameterValue| raw::Parameter {
        name: name.into(),
        value: v.into(),
    };
    let r = call(
        &cli,
        &set,
        SetParametersRequest {
            parameter: vec![
                p("rate_hz", ParameterValue::Double(50.0)),
                p("rate_hz", ParameterValue::Double(-3.0)),
                p("mode", ParameterValue::String("c".into())),
                p("fixed", ParameterValue::Integer(1)),
                p("use_sim_time", ParameterValue::Boolean(true)),
            ],
        },
    );
    assert!(r.results[0].successful, "{:?}", r.results[0]);
    assert_eq!(
        r.results[1].reason,
        "parameter 'rate_hz' = -3 is out of range [1, 1000]"
    );
    assert!(!r.results[2].successful && r.results[2].reason.contains("not one of"));
    assert_eq!(r.results[3].reason, "parameter 'fixed' is read-only");
    assert_eq!(r.results[4].reason, "parameter 'use_sim_time' is read-only");
    assert_eq!(
        target.param::<f64>("rate_hz").unwrap(),
        50.0,
        "the node sees the new value"
    );
    assert_eq!(target.param::<String>("mode").unwrap(), "a");
}

#[test]
fn service_round_trip_on_the_cyclone_mapping() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let domain = 2;
    let mut server_node = start(
        "trigger_server",
        domain,
        &["--ros-args", "-r", "~/trigger:=/remapped_trigger"],
        |_| {},
    );
    let server = server_node
        .create_service::<TriggerRequest, TriggerResponse>("~/trigger")
        .unwrap();
    let serve = smol::spawn(async move {
        use futures::StreamExt;
        let requests = server.receive_request_stream();
        futures::pin_mut!(requests);
        let mut served = 0;
        while let Some(Ok((id, _req))) = requests.next().await {
            served += 1;
            let resp = TriggerResponse {
                success: true,
                message: format!("served {served}"),
            };
            server.async_send_response(id, Wire(resp)).await.unwrap();
        }
    });
    let mut client_node = start("trigger_client", domain, &[], |_| {});
    let client = client_node
        .create_client::<TriggerRequest, TriggerResponse>("/remapped_trigger")
        .unwrap();
    let r = call(&client_node, &client, Wire(TriggerRequest::default()));
    assert!(r.0.success);
    assert!(r.0.message.starts_with("served "), "{}", r.0.message);
    drop(serve);
}

#[test]
fn sim_time_follows_clock() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let domain = 3;
    let sim = start(
        "sim_clock_user",
        domain,
        &["--ros-args", "-p", "use_sim_time:=true"],
        |_| {},
    );
    assert!(sim.clock().uses_sim_time());
    assert_eq!(
        sim.now().as_nanos(),
        0,
        "no /clock yet: time is zero as in rclcpp"
    );
    let mut publisher_node = start("clock_source", domain, &[], |_| {});
    let clock_pub = publisher_node
        .create_publisher::<ClockMsg>("/clock", qos::reliable())
        .unwrap();
    let deadline = Instant::now() + TIMEOUT;
    let target = msgs::builtin_interfaces::msg::Time {
        sec: 1234,
        nanosec: 500_000_000,
    };
    while Instant::now() < deadline && sim.now() != target {
        clock_pub
            .publish(ClockMsg {
                clock: target.clone(),
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(sim.now(), target);
    // A sleep in sim time ends when /clock passes its deadline, not on wall time.
    let shutdown = sim.shutdown().clone();
    let clock = sim.clock().clone();
    let waiter =
        std::thread::spawn(move || smol::block_on(clock.sleep(Duration::from_secs(10), &shutdown)));
    std::thread::sleep(Duration::from_millis(100));
    assert!(
        !waiter.is_finished(),
        "sim sleep ended without /clock moving"
    );
    let later = msgs::builtin_interfaces::msg::Time {
        sec: 1245,
        nanosec: 0,
    };
    let start_wait = Instant::now();
    while !waiter.is_finished() && start_wait.elapsed() < TIMEOUT {
        clock_pub
            .publish(ClockMsg {
                clock: later.clone(),
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(waiter.join().unwrap(), "sleep reported shutdown");
}

/// Lockstep: a node's rate reports each deadline on /lockstep/ack before it waits, once per
/// deadline, and only after the previous tick's work (what a lockstep simulator waits for).
#[test]
fn lockstep_rate_acknowledges_each_tick() {
    use msgs::head_msgs::msg::LockstepAck;
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let domain = 5;
    let mut sim = start("sim_side", domain, &[], |_| {});
    let acks = sim
        .create_subscription::<LockstepAck>("/lockstep/ack", node_runtime::lockstep::ack_qos())
        .unwrap();
    let clock_pub = sim
        .create_publisher::<ClockMsg>("/clock", qos::reliable())
        .unwrap();
    let stepper = start(
        "stepper",
        domain,
        &[
            "--ros-args",
            "-p",
            "use_sim_time:=true",
            "-p",
            "lockstep:=true",
            "-p",
            "lockstep_deadline_s:=0.005",
        ],
        |_| {},
    );
    let lockstep = stepper.lockstep().expect("lockstep on");
    let mut rate = stepper.named_rate("control", 50.0);
    assert!(rate.in_lockstep());
    let shutdown = stepper.shutdown().clone();
    let loop_thread = std::thread::spawn(move || {
        smol::block_on(async {
            let mut ticks = 0;
            while ticks < 3 && rate.sleep().await {
                ticks += 1;
            }
            // The fourth sleep reports the fourth deadline, then waits (cancelled by shutdown).
            let _ = rate.sleep().await;
            ticks
        })
    });
    let next_ack = |after: Instant| -> Option<LockstepAck> {
        while after.elapsed() < TIMEOUT {
            if let Ok(Some((ack, _))) = acks.take() {
                return Some(ack);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    };
    let t0 = Instant::now();
    let first = next_ack(t0).expect("the first deadline is reported before any /clock");
    assert_eq!(first.loop_name, "/stepper:control");
    assert!(first.trigger_topic.is_empty());
    assert_eq!(first.deadline_s, 0.005);
    assert_eq!(
        first.next_wake.as_nanos(),
        20_000_000,
        "one period after zero"
    );
    // Time moves on only as the loop answers: each /clock reaching the deadline yields one
    // acknowledgement naming the next one.
    let mut wake = first.next_wake.as_nanos();
    for _ in 0..3 {
        let t = Instant::now();
        let mut ack = None;
        while ack.is_none() && t.elapsed() < TIMEOUT {
            clock_pub
                .publish(ClockMsg {
                    clock: msgs::builtin_interfaces::msg::Time::from_nanos(wake),
                })
                .unwrap();
            std::thread::sleep(Duration::from_millis(10));
            ack = acks.take().ok().flatten().map(|(a, _)| a);
        }
        let ack = ack.expect("an acknowledgement after the deadline was reached");
        assert_eq!(ack.done_at.as_nanos(), wake, "done at the tick's time");
        assert_eq!(ack.next_wake.as_nanos(), wake + 20_000_000);
        wake = ack.next_wake.as_nanos();
    }
    std::thread::sleep(Duration::from_millis(100));
    assert!(
        acks.take().ok().flatten().is_none(),
        "one acknowledgement per deadline, none while /clock stands still"
    );
    shutdown.request();
    assert_eq!(loop_thread.join().unwrap(), 3);
    assert_eq!(lockstep.counts(), (4, 0));
}

/// lockstep without use_sim_time is refused at start with the parameter named.
#[test]
fn lockstep_needs_sim_time() {
    let e = RosNode::try_init_with(
        InitOptions {
            name: "no_clock".into(),
            namespace: "/".into(),
            args: ["--ros-args", "-p", "lockstep:=true"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            network: NetworkConfig {
                domain_id: 6,
                localhost_only: true,
            },
            handle_signals: false,
            install_logger: false,
        },
        |_| {},
    )
    .err()
    .expect("refused");
    assert!(e.to_string().contains("parameter 'lockstep'"), "{e}");
    assert!(e.to_string().contains("use_sim_time"), "{e}");
    assert_eq!(e.exit_code(), 2);
}

#[test]
fn action_round_trip_goal_feedback_result() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    use msgs::head_msgs::action::{DeliverFeedback, DeliverGoal, DeliverResult};
    use node_runtime::{
        action::{ActionRequest, GoalEnd},
        ros2_client::{
            action::GoalStatusEnum, action_msgs::CancelGoalResponseEnum, builtin_interfaces::Time,
        },
    };
    let domain = 4;
    let mut server_node = start("deliver_server", domain, &[], |_| {});
    let server = server_node
        .create_goal_server::<DeliverGoal, DeliverResult, DeliverFeedback>("deliver")
        .unwrap();
    // The server answers its goal at once, before the client can have asked for the result,
    // and then keeps serving: every result request for the ended goal is answered.
    let serve = smol::spawn(async move {
        let ActionRequest::Goal(goal) = server.next().await.unwrap() else {
            panic!("expected a goal first");
        };
        let reason = format!(
            "pixel {} {}",
            goal.goal.pixel.point.x, goal.goal.pixel.point.y
        );
        let id = server.accept(goal).unwrap();
        server
            .feedback(
                id,
                DeliverFeedback {
                    phase: 1,
                    distance_m: 2.5,
                },
            )
            .unwrap();
        let result = DeliverResult {
            success: true,
            reason,
            hand_error_m: 0.04,
        };
        server.finish(id, GoalEnd::Succeeded, result).unwrap();
        loop {
            match server.next().await.unwrap() {
                ActionRequest::Goal(g) => server.reject(g).unwrap(),
                ActionRequest::Cancel(c) => server.answer_cancel(c, &[]).unwrap(),
            }
        }
    });
    let mut client_node = start("deliver_client", domain, &[], |_| {});
    let client = client_node
        .create_action_client::<DeliverGoal, DeliverResult, DeliverFeedback>("/deliver")
        .unwrap();
    let mut goal = DeliverGoal::default();
    goal.pixel.point.x = 320.0;
    goal.pixel.point.y = 200.0;
    smol::block_on(async {
        // An action is three services and two topics, matched independently: wait for the two
        // services the client uses, as `ros2 action send_goal` does.
        futures::select! {
            _ = client.goal_client().wait_for_service(client_node.ros_node()).fuse() => {}
            _ = smol::Timer::after(TIMEOUT).fuse() => panic!("action server not discovered"),
        }
        futures::select! {
            _ = client.result_client().wait_for_service(client_node.ros_node()).fuse() => {}
            _ = smol::Timer::after(TIMEOUT).fuse() => panic!("action result service not discovered"),
        }
        let (goal_id, response) = futures::select! {
            r = client.async_send_goal(Wire(goal)).fuse() => r.unwrap(),
            _ = smol::Timer::after(TIMEOUT).fuse() => panic!("no goal response"),
        };
        assert!(response.accepted);
        // A request or reply sent before both ends matched is lost (volatile services); the
        // client asks again after RESULT_RETRY, and the server answers every request. Two
        // answers in a row show that a result is not consumed by the first request.
        for attempt in ["first", "second"] {
            let deadline = Instant::now() + TIMEOUT;
            let (status, result) = loop {
                futures::select! {
                    r = client.async_request_result(goal_id).fuse() => break r.unwrap(),
                    _ = smol::Timer::after(RESULT_RETRY).fuse() => {
                        assert!(Instant::now() < deadline, "no answer to the {attempt} result request");
                    }
                }
            };
            assert_eq!(status, GoalStatusEnum::Succeeded, "{attempt}");
            assert!(result.0.success);
            assert_eq!(result.0.reason, "pixel 320 200");
        }
        // The ended goal cannot be canceled; the server says so itself.
        let deadline = Instant::now() + TIMEOUT;
        let response = loop {
            futures::select! {
                r = client.async_cancel_goal(goal_id, Time::ZERO).fuse() => break r.unwrap(),
                _ = smol::Timer::after(RESULT_RETRY).fuse() => {
                    assert!(Instant::now() < deadline, "no answer to the cancel request");
                }
            }
        };
        assert_eq!(response.return_code, CancelGoalResponseEnum::GoalTerminated);
        assert!(response.goals_canceling.is_empty());
    });
    drop(serve);
}

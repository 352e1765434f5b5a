//! The node's parameter store and the six `rcl_interfaces` parameter services
//! (`~/get_parameters`, `~/get_parameter_types`, `~/set_parameters`,
//! `~/set_parameters_atomically`, `~/list_parameters`, `~/describe_parameters`) that
//! `ros2 param` uses, on the Cyclone DDS service mapping like every service of this runtime,
//! with full descriptors (type, description, range or choices, read-only) and the same
//! validation as at start. Changes are announced on `/parameter_events`.

use std::{
    collections::BTreeMap,
    sync::{Arc, Mutex},
};

use futures::{FutureExt, StreamExt};
use ros2_client::{
    builtin_interfaces::Time as RosTime,
    parameters::raw,
    rcl_interfaces::{
        DescribeParametersRequest, DescribeParametersResponse, GetParameterTypesRequest,
        GetParameterTypesResponse, GetParametersRequest, GetParametersResponse,
        ListParametersRequest, ListParametersResponse, ListParametersResult,
        SetParametersAtomicallyResponse, SetParametersRequest, SetParametersResponse,
    },
    Message, Name, Node, Parameter, ParameterValue, Publisher, Server, ServiceTypeName,
};

use crate::params::{Constraint, ParamDecl, ParamError, ParamType};

/// The declared parameters and their current values, shared by the node handle and the
/// parameter services.
pub struct ParamStore {
    decls: Arc<Vec<ParamDecl>>,
    values: Mutex<BTreeMap<String, ParameterValue>>,
}

impl ParamStore {
    pub fn new(decls: Arc<Vec<ParamDecl>>, values: BTreeMap<String, ParameterValue>) -> Self {
        Self {
            decls,
            values: Mutex::new(values),
        }
    }

    pub fn decls(&self) -> &[ParamDecl] {
        &self.decls
    }

    pub fn get(&self, name: &str) -> Option<ParameterValue> {
        self.values.lock().ok()?.get(name).cloned()
    }

    fn decl(&self, name: &str) -> Option<&ParamDecl> {
        self.decls.iter().find(|d| d.name == name)
    }

    /// The value a run-time set would store, or why it is refused. An int is accepted for a
    /// double, as at start.
    pub fn validate(&self, name: &str, value: ParameterValue) -> Result<ParameterValue, String> {
        let d = self
            .decl(name)
            .ok_or_else(|| format!("parameter '{name}' is not declared by this node"))?;
        if d.read_only {
            return Err(ParamError::ReadOnly { name: name.into() }.to_string());
        }
        let value = d.coerce(value).map_err(|e| e.to_string())?;
        d.check(&value).map_err(|e| e.to_string())?;
        Ok(value)
    }

    /// Set one parameter (validated). Returns the stored value.
    pub fn set(&self, name: &str, value: ParameterValue) -> Result<ParameterValue, String> {
        let value = self.validate(name, value)?;
        if let Ok(mut values) = self.values.lock() {
            values.insert(name.to_owned(), value.clone());
        }
        Ok(value)
    }

    /// rclcpp's ListParameters semantics: without prefixes, names with fewer than `depth`
    /// dots (0 = any); with prefixes, names equal to one or under `prefix.` within `depth`.
    pub fn list(&self, prefixes: &[String], depth: u64) -> ListParametersResult {
        let within_depth = |dots: usize| depth == 0 || (dots as u64) < depth;
        let mut result = ListParametersResult {
            names: vec![],
            prefixes: vec![],
        };
        for d in self.decls.iter() {
            let name = &d.name;
            let listed = if prefixes.is_empty() {
                within_depth(name.matches('.').count())
            } else {
                prefixes.iter().any(|p| {
                    name == p
                        || name
                            .strip_prefix(p.as_str())
                            .and_then(|rest| rest.strip_prefix('.'))
                            .is_some_and(|rest| within_depth(rest.matches('.').count()))
                })
            };
            if listed {
                result.names.push(name.clone());
                if let Some((namespace, _)) = name.rsplit_once('.') {
                    if !result.prefixes.iter().any(|p| p == namespace) {
                        result.prefixes.push(namespace.to_owned());
                    }
                }
            }
        }
        result
    }

    fn describe(&self, name: &str) -> raw::ParameterDescriptor {
        let Some(d) = self.decl(name) else {
            return raw::ParameterDescriptor {
                name: name.to_owned(),
                r#type: raw::ParameterType::NOT_SET,
                description: String::new(),
                additional_constraints: String::new(),
                read_only: false,
                dynamic_typing: false,
                floating_point_range: vec![],
                integer_range: vec![],
            };
        };
        let (integer_range, floating_point_range) = match d.constraint {
            Constraint::IntRange { min, max } => (
                vec![raw::IntegerRange {
                    from_value: min,
                    to_value: max,
                    step: 0,
                }],
                vec![],
            ),
            Constraint::DoubleRange { min, max } => (
                vec![],
                vec![raw::FloatingPointRange {
                    from_value: min,
                    to_value: max,
                    step: 0.0,
                }],
            ),
            _ => (vec![], vec![]),
        };
        raw::ParameterDescriptor {
            name: name.to_owned(),
            r#type: type_code(d.ty),
            description: d.description.clone(),
            additional_constraints: match d.constraint {
                Constraint::Choices(_) => d.constraint_text(),
                _ => String::new(),
            },
            read_only: d.read_only,
            dynamic_typing: false,
            floating_point_range,
            integer_range,
        }
    }
}

fn type_code(ty: ParamType) -> u8 {
    match ty {
        ParamType::Bool => raw::ParameterType::BOOL,
        ParamType::Int => raw::ParameterType::INTEGER,
        ParamType::Double => raw::ParameterType::DOUBLE,
        ParamType::String => raw::ParameterType::STRING,
        ParamType::ByteArray => raw::ParameterType::BYTE_ARRAY,
        ParamType::BoolArray => raw::ParameterType::BOOL_ARRAY,
        ParamType::IntArray => raw::ParameterType::INTEGER_ARRAY,
        ParamType::DoubleArray => raw::ParameterType::DOUBLE_ARRAY,
        ParamType::StringArray => raw::ParameterType::STRING_ARRAY,
    }
}

fn ok_result() -> raw::SetParametersResult {
    raw::SetParametersResult {
        successful: true,
        reason: String::new(),
    }
}

fn err_result(reason: String) -> raw::SetParametersResult {
    raw::SetParametersResult {
        successful: false,
        reason,
    }
}

/// The six servers and the event writer, moved into the task that answers them.
pub struct ParamServices {
    store: Arc<ParamStore>,
    node_fqn: String,
    events: Publisher<raw::ParameterEvent>,
    get: Server<GetParametersRequest, GetParametersResponse>,
    get_types: Server<GetParameterTypesRequest, GetParameterTypesResponse>,
    set: Server<SetParametersRequest, SetParametersResponse>,
    set_atomically: Server<SetParametersRequest, SetParametersAtomicallyResponse>,
    list: Server<ListParametersRequest, ListParametersResponse>,
    describe: Server<DescribeParametersRequest, DescribeParametersResponse>,
}

fn server<Req, Resp>(
    node: &mut Node,
    node_fqn: &str,
    service: &str,
    ty: &str,
) -> anyhow::Result<Server<Req, Resp>>
where
    Req: Message + Clone + 'static,
    Resp: Message + 'static,
{
    let name = Name::parse(&format!("{node_fqn}/{service}"))
        .map_err(|e| anyhow::anyhow!("parameter service name {node_fqn}/{service}: {e:?}"))?;
    node.create_server(
        crate::node::SERVICE_MAPPING,
        &name,
        &ServiceTypeName::new("rcl_interfaces", ty),
        crate::node::service_qos(),
        crate::node::service_qos(),
    )
    .map_err(|e| anyhow::anyhow!("cannot create {node_fqn}/{service}: {e}"))
}

impl ParamServices {
    pub fn new(
        node: &mut Node,
        context: &ros2_client::Context,
        store: Arc<ParamStore>,
    ) -> anyhow::Result<Self> {
        let node_fqn = node.fully_qualified_name();
        let events_topic = context.get_parameter_events_topic();
        let events = node
            .create_publisher(&events_topic, None)
            .map_err(|e| anyhow::anyhow!("cannot publish /parameter_events: {e}"))?;
        Ok(Self {
            get: server(node, &node_fqn, "get_parameters", "GetParameters")?,
            get_types: server(node, &node_fqn, "get_parameter_types", "GetParameterTypes")?,
            set: server(node, &node_fqn, "set_parameters", "SetParameters")?,
            set_atomically: server(
                node,
                &node_fqn,
                "set_parameters_atomically",
                "SetParametersAtomically",
            )?,
            list: server(node, &node_fqn, "list_parameters", "ListParameters")?,
            describe: server(node, &node_fqn, "describe_parameters", "DescribeParameters")?,
            store,
            node_fqn,
            events,
        })
    }

    fn announce(&self, changed: Vec<(String, ParameterValue)>) {
        if changed.is_empty() {
            return;
        }
        let event = raw::ParameterEvent {
            stamp: RosTime::now(),
            node: self.node_fqn.clone(),
            new_parameters: vec![],
            changed_parameters: changed
                .into_iter()
                .map(|(name, value)| raw::Parameter {
                    name,
                    value: value.into(),
                })
                .collect(),
            deleted_parameters: vec![],
        };
        if let Err(e) = self.events.publish(event) {
            log::warn!("cannot publish /parameter_events: {e:?}");
        }
    }

    fn handle_set(&self, req: SetParametersRequest) -> SetParametersResponse {
        let mut changed = Vec::new();
        let results = req
            .parameter
            .into_iter()
            .map(|p| {
                let Parameter { name, value } = Parameter::from(p);
                match self.store.set(&name, value) {
                    Ok(stored) => {
                        log::info!(
                            "parameter '{name}' set to {}",
                            crate::params::DisplayValue(stored.clone())
                        );
                        changed.push((name, stored));
                        ok_result()
                    }
                    Err(reason) => {
                        log::warn!("refused to set parameter: {reason}");
                        err_result(reason)
                    }
                }
            })
            .collect();
        self.announce(changed);
        SetParametersResponse { results }
    }

    fn handle_set_atomically(&self, req: SetParametersRequest) -> SetParametersAtomicallyResponse {
        let params: Vec<Parameter> = req.parameter.into_iter().map(Parameter::from).collect();
        let mut validated = Vec::new();
        for Parameter { name, value } in params {
            match self.store.validate(&name, value) {
                Ok(v) => validated.push((name, v)),
                Err(reason) => {
                    return SetParametersAtomicallyResponse {
                        result: err_result(reason),
                    }
                }
            }
        }
        for (name, value) in &validated {
            // Already validated: a failure here would only be a lock poisoning.
            if let Err(reason) = self.store.set(name, value.clone()) {
                return SetParametersAtomicallyResponse {
                    result: err_result(reason),
                };
            }
        }
        self.announce(validated);
        SetParametersAtomicallyResponse {
            result: ok_result(),
        }
    }

    /// Answer requests until the servers are dropped.
    pub async fn serve(self) {
        let get = self.get.receive_request_stream();
        let get_types = self.get_types.receive_request_stream();
        let set = self.set.receive_request_stream();
        let set_atomically = self.set_atomically.receive_request_stream();
        let list = self.list.receive_request_stream();
        let describe = self.describe.receive_request_stream();
        futures::pin_mut!(get, get_types, set, set_atomically, list, describe);
        loop {
            futures::select! {
                r = get.select_next_some() => if let Ok((id, req)) = r {
                    let values = req.names.iter()
                        .map(|n| self.store.get(n).unwrap_or(ParameterValue::NotSet).into())
                        .collect();
                    let _ = self.get.async_send_response(id, GetParametersResponse { values }).await;
                },
                r = get_types.select_next_some() => if let Ok((id, req)) = r {
                    let values = req.names.iter()
                        .map(|n| self.store.decl(n).map_or(raw::ParameterType::NOT_SET, |d| type_code(d.ty)))
                        .collect();
                    let _ = self.get_types.async_send_response(id, GetParameterTypesResponse { values }).await;
                },
                r = set.select_next_some() => if let Ok((id, req)) = r {
                    let resp = self.handle_set(req);
                    let _ = self.set.async_send_response(id, resp).await;
                },
                r = set_atomically.select_next_some() => if let Ok((id, req)) = r {
                    let resp = self.handle_set_atomically(req);
                    let _ = self.set_atomically.async_send_response(id, resp).await;
                },
                r = list.select_next_some() => if let Ok((id, req)) = r {
                    let result = self.store.list(&req.prefixes, req.depth);
                    let _ = self.list.async_send_response(id, ListParametersResponse { result }).await;
                },
                r = describe.select_next_some() => if let Ok((id, req)) = r {
                    let values = req.names.iter().map(|n| self.store.describe(n)).collect();
                    let _ = self.describe.async_send_response(id, DescribeParametersResponse { values }).await;
                },
                complete => break,
            }
        }
    }
}

/// Keep the compiler honest about the future being spawnable.
#[allow(dead_code)]
fn assert_send<T: Send>(_: &T) {}
#[allow(dead_code)]
fn serve_is_send(s: ParamServices) {
    assert_send(&s.serve().boxed());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Declarations;

    fn store() -> ParamStore {
        let mut d = Declarations::default();
        d.double("rate_hz", 10.0)
            .range(1.0, 1000.0)
            .description("rate");
        d.string("mode", "a").choices(&["a", "b"]);
        d.int("fixed", 1).read_only();
        d.bool("filter.enabled", true);
        d.double("filter.gains.kp", 1.0);
        let values = d
            .list()
            .iter()
            .map(|d| (d.name.clone(), d.default.clone().unwrap()))
            .collect();
        ParamStore::new(Arc::new(d.decls), values)
    }

    #[test]
    fn run_time_sets_follow_the_start_rules() {
        let s = store();
        assert_eq!(
            s.set("rate_hz", ParameterValue::Integer(5)),
            Ok(ParameterValue::Double(5.0))
        );
        assert_eq!(s.get("rate_hz"), Some(ParameterValue::Double(5.0)));
        assert_eq!(
            s.set("rate_hz", ParameterValue::Double(0.5)).unwrap_err(),
            "parameter 'rate_hz' = 0.5 is out of range [1, 1000]"
        );
        assert!(s.set("mode", ParameterValue::String("c".into())).is_err());
        assert_eq!(
            s.set("fixed", ParameterValue::Integer(2)).unwrap_err(),
            "parameter 'fixed' is read-only"
        );
        assert!(s
            .set("nope", ParameterValue::Integer(2))
            .unwrap_err()
            .contains("not declared"));
        assert_eq!(
            s.get("rate_hz"),
            Some(ParameterValue::Double(5.0)),
            "refusals change nothing"
        );
    }

    #[test]
    fn list_and_describe() {
        let s = store();
        let all = s.list(&[], 0);
        assert_eq!(all.names.len(), 5);
        assert_eq!(all.prefixes, ["filter", "filter.gains"]);
        let top = s.list(&[], 1);
        assert_eq!(top.names, ["rate_hz", "mode", "fixed"]);
        let filter = s.list(&["filter".into()], 1);
        assert_eq!(filter.names, ["filter.enabled"]);
        let d = s.describe("rate_hz");
        assert_eq!(d.r#type, raw::ParameterType::DOUBLE);
        assert_eq!(d.description, "rate");
        assert_eq!(d.floating_point_range[0].to_value, 1000.0);
        assert!(s.describe("fixed").read_only);
        assert_eq!(
            s.describe("mode").additional_constraints,
            "one of [\"a\", \"b\"]"
        );
        assert_eq!(s.describe("nope").r#type, raw::ParameterType::NOT_SET);
    }
}

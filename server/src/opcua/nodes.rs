//! The address space of the cell (docs/opcua.md, "Address space"): the
//! object `Cell` under `Objects`, namespace [`super::NAMESPACE`], with one
//! variable per [`Var`] and one method per [`Method`], and the node manager
//! that serves them ([`CellNodes`]: async-opcua's in-memory node manager
//! with the cell's method calls).
//!
//! Node ids are strings: `Cell`, `Cell.<name>` for its variables and
//! methods, `Cell.<method>.InputArguments` / `.OutputArguments`; browse
//! names are the names in the cell's namespace.

use async_trait::async_trait;
use opcua::server::address_space::{
    AccessLevel, AddressSpace, EventNotifier, MethodBuilder, ObjectBuilder, VariableBuilder,
};
use opcua::server::diagnostics::NamespaceMetadata;
use opcua::server::node_manager::memory::{
    InMemoryNodeManagerBuilder, InMemoryNodeManagerImpl, InMemoryNodeManagerImplBuilder,
};
use opcua::server::node_manager::{MethodCall, NodeManagerBuilder, RequestContext, ServerContext};
use opcua::sync::RwLock;
use opcua::types::{
    DataTypeId, NodeId, ObjectId, ObjectTypeId, QualifiedName, StatusCode, VariableTypeId, Variant,
};

use super::methods::Method;
use super::NAMESPACE;
use super::{node_id, CELL};
use std::sync::Arc;

use crate::ops::{Caller, Role, Services};

/// A variable of `Cell`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Var {
    /// `holding`, `moving` or `fault` (the state's `mode`).
    Mode,
    /// Simulated (or plant) time, s.
    Time,
    /// Estimated reflector `[x, y, z]`, m.
    Reflector,
    /// Estimated connection point `[x, y, z]`, m.
    ConnectionPoint,
    /// Reflector set point now `[x, y, z]`, m.
    Reference,
    /// Commanded cable forces `[f1, f2, f3]`, N.
    CableForces,
    /// `[theta, phi, theta_dot, phi_dot]`, rad and rad/s.
    Pendulum,
    /// The held payload's name, "" when none.
    Payload,
    /// The estimate runs on fewer sensors than the full set.
    Degraded,
    /// The active goal's id, 0 when none.
    ActiveGoal,
}

impl Var {
    /// Every variable, in the order of docs/opcua.md.
    pub const ALL: [Var; 10] = [
        Var::Mode,
        Var::Time,
        Var::Reflector,
        Var::ConnectionPoint,
        Var::Reference,
        Var::CableForces,
        Var::Pendulum,
        Var::Payload,
        Var::Degraded,
        Var::ActiveGoal,
    ];

    /// Browse name (and the last part of the node id).
    pub fn name(self) -> &'static str {
        match self {
            Var::Mode => "Mode",
            Var::Time => "Time",
            Var::Reflector => "Reflector",
            Var::ConnectionPoint => "ConnectionPoint",
            Var::Reference => "Reference",
            Var::CableForces => "CableForces",
            Var::Pendulum => "Pendulum",
            Var::Payload => "Payload",
            Var::Degraded => "Degraded",
            Var::ActiveGoal => "ActiveGoal",
        }
    }

    fn data_type(self) -> DataTypeId {
        match self {
            Var::Mode | Var::Payload => DataTypeId::String,
            Var::Degraded => DataTypeId::Boolean,
            Var::ActiveGoal => DataTypeId::UInt64,
            _ => DataTypeId::Double,
        }
    }

    /// Array length, for the arrays.
    fn len(self) -> Option<u32> {
        match self {
            Var::Reflector | Var::ConnectionPoint | Var::Reference | Var::CableForces => Some(3),
            Var::Pendulum => Some(4),
            _ => None,
        }
    }

    fn description(self) -> &'static str {
        match self {
            Var::Mode => "holding (at rest on a set point), moving (a goal is active) or fault",
            Var::Time => "simulated (or plant) time, s",
            Var::Reflector => "estimated reflector [x, y, z], m (world frame, z up)",
            Var::ConnectionPoint => "estimated connection point [x, y, z], m",
            Var::Reference => "reflector set point now [x, y, z], m",
            Var::CableForces => "commanded cable forces [f1, f2, f3], N",
            Var::Pendulum => "pendulum [theta, phi, theta_dot, phi_dot], rad and rad/s",
            Var::Payload => "name of the payload the gripper holds, empty when none",
            Var::Degraded => "the estimate runs on fewer sensors than the full set",
            Var::ActiveGoal => "id of the active goal, 0 when none",
        }
    }

    /// The value before the first snapshot is published.
    fn initial(self) -> Variant {
        match (self.data_type(), self.len()) {
            (_, Some(n)) => Variant::from(vec![0.0f64; n as usize]),
            (DataTypeId::String, _) => Variant::from(""),
            (DataTypeId::Boolean, _) => Variant::from(false),
            (DataTypeId::UInt64, _) => Variant::from(0u64),
            _ => Variant::from(0.0f64),
        }
    }
}

/// Whether `method_id` is one of the cell's methods that change something
/// (in any namespace but 0, where the cell's nodes are not).
pub fn changes_something(method_id: &NodeId) -> bool {
    method_id.namespace != 0
        && Method::of(method_id, method_id.namespace).is_some_and(Method::changes_something)
}

/// The cell's node manager: async-opcua's in-memory node manager with the
/// cell's method calls ([`super::methods`]).
pub struct CellNodes {
    services: Arc<Services>,
    ns: u16,
}

impl CellNodes {
    /// The namespace index of [`NAMESPACE`] on this server.
    pub fn namespace(&self) -> u16 {
        self.ns
    }
}

/// The node manager over `app`, for [`opcua::server::ServerBuilder::with_node_manager`].
pub fn builder(services: Arc<Services>) -> impl NodeManagerBuilder {
    InMemoryNodeManagerBuilder::new(CellNodesBuilder { services })
}

struct CellNodesBuilder {
    services: Arc<Services>,
}

impl InMemoryNodeManagerImplBuilder for CellNodesBuilder {
    type Impl = CellNodes;

    fn build(self, context: ServerContext, address_space: &mut AddressSpace) -> CellNodes {
        let ns = context
            .type_tree
            .write()
            .namespaces_mut()
            .add_namespace(NAMESPACE);
        address_space.add_namespace(NAMESPACE, ns);
        // Here rather than in `init` (when the server runs): the publisher
        // writes the variables from the start.
        populate(address_space, ns);
        CellNodes {
            services: self.services,
            ns,
        }
    }
}

#[async_trait]
impl InMemoryNodeManagerImpl for CellNodes {
    async fn init(&self, _address_space: &mut AddressSpace, _context: ServerContext) {}

    fn name(&self) -> &str {
        "cabletwin"
    }

    fn namespaces(&self) -> Vec<NamespaceMetadata> {
        vec![NamespaceMetadata {
            namespace_uri: NAMESPACE.to_string(),
            namespace_index: self.ns,
            ..Default::default()
        }]
    }

    async fn call(
        &self,
        context: &RequestContext,
        _address_space: &RwLock<AddressSpace>,
        methods_to_call: &mut [&mut &mut MethodCall],
    ) -> Result<(), StatusCode> {
        for call in methods_to_call.iter_mut() {
            let Some(method) = Method::of(call.method_id(), self.ns) else {
                continue;
            };
            // async-opcua has asked the same before the call reached here
            // (`AuthManager::is_user_executable`); asked again so no path
            // around it can change the robot.
            let operator = context
                .authenticator
                .is_user_executable(&context.token, call.method_id());
            // A caller without the operator's identity is refused by the
            // operations layer, recorded in the audit like any refusal.
            let caller = Caller {
                role: if operator {
                    Role::Operator
                } else {
                    Role::Anonymous
                },
                // async-opcua keeps no peer address: the session is the
                // source its requests are counted to (the sessions are
                // capped in all: opcua::MAX_SESSIONS).
                remote: format!("opc.tcp session {}", context.session_id),
            };
            super::methods::run(&self.services, method, &caller, call).await;
        }
        Ok(())
    }
}

/// Adds `Cell` with its variables and methods to `space`.
fn populate(space: &mut AddressSpace, ns: u16) {
    let cell = NodeId::new(ns, CELL);
    ObjectBuilder::new(&cell, QualifiedName::new(ns, CELL), CELL)
        .description("the cable robot's cell: its state at 20 Hz and its goals")
        .event_notifier(EventNotifier::empty())
        .organized_by(ObjectId::ObjectsFolder)
        .has_type_definition(ObjectTypeId::BaseObjectType)
        .insert(space);
    for var in Var::ALL {
        let mut b = VariableBuilder::new(
            &node_id(ns, var.name()),
            QualifiedName::new(ns, var.name()),
            var.name(),
        )
        .description(var.description())
        .data_type(var.data_type())
        .access_level(AccessLevel::CURRENT_READ)
        .user_access_level(AccessLevel::CURRENT_READ)
        .minimum_sampling_interval(super::MIN_INTERVAL_MS)
        .has_type_definition(VariableTypeId::BaseDataVariableType)
        .component_of(cell.clone())
        .value(var.initial());
        if let Some(n) = var.len() {
            b = b.value_rank(1).array_dimensions(&[n]);
        }
        b.insert(space);
    }
    for method in Method::ALL {
        let id = node_id(ns, method.name());
        let mut b = MethodBuilder::new(&id, QualifiedName::new(ns, method.name()), method.name())
            .description(method.description())
            .component_of(cell.clone())
            .executable(true)
            .user_executable(true);
        let inputs = method.inputs();
        if !inputs.is_empty() {
            b = b.input_args(
                space,
                &NodeId::new(ns, format!("{CELL}.{}.InputArguments", method.name())),
                &inputs,
            );
        }
        let outputs = method.outputs();
        if !outputs.is_empty() {
            b = b.output_args(
                space,
                &NodeId::new(ns, format!("{CELL}.{}.OutputArguments", method.name())),
                &outputs,
            );
        }
        b.insert(space);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_names() {
        assert_eq!(node_id(2, "MoveTo"), NodeId::new(2, "Cell.MoveTo"));
        assert_eq!(
            Method::of(&NodeId::new(3, "Cell.Stop"), 3),
            Some(Method::Stop)
        );
        assert_eq!(Method::of(&NodeId::new(2, "Cell.Stop"), 3), None);
        assert!(changes_something(&NodeId::new(2, "Cell.MoveTo")));
        assert!(!changes_something(&NodeId::new(2, "Cell.GoalStatus")));
        assert!(!changes_something(&NodeId::new(0, "Cell.MoveTo")));
        assert!(!changes_something(&NodeId::new(2, "Cell.Mode")));
    }

    #[test]
    fn the_address_space_has_every_node() {
        let mut space = AddressSpace::new();
        space.add_namespace(NAMESPACE, 2);
        populate(&mut space, 2);
        assert!(space.find(&NodeId::new(2, CELL)).is_some());
        for v in Var::ALL {
            assert!(space.find(&node_id(2, v.name())).is_some(), "{v:?}");
        }
        for m in Method::ALL {
            assert!(space.find(&node_id(2, m.name())).is_some(), "{m:?}");
        }
        assert!(space
            .find(&NodeId::new(2, "Cell.MoveTo.InputArguments"))
            .is_some());
        assert!(space
            .find(&NodeId::new(2, "Cell.Stop.InputArguments"))
            .is_none());
    }
}

//! `POST /api/goals/preview`: what a goal would do, before the robot does
//! it ([`crate::ops::preview`]). Nothing is queued, applied or moved.

use axum::extract::State;
use axum::response::Response;
use serde_json::Value;

use super::error::ErrorBody;
use super::json::JsonBody;
use super::AppState;
use crate::ops::preview::{PreviewView, MAX_MASS_KG};
use crate::ops::{Caller, Operation};

/// Run a goal on a copy of the twin before sending it: the body of
/// `POST /api/goals`, optionally with candidate `gains` (merged as
/// `PATCH /api/gains` merges them) and `payload` or `mass` (what the
/// reflector would carry). Nothing is queued, applied or moved.
#[utoipa::path(post, path = "/api/goals/preview", tag = "goals",
    request_body = PreviewBody,
    security(("bearer" = [])),
    responses(
        (status = 200, description = "the prediction, or `feasible: false` with the reason", body = PreviewView),
        (status = 400, description = "not JSON, wrong types or unknown fields", body = ErrorBody),
        (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
        (status = 403, description = "`forbidden_role`: the viewer's token (a preview runs on the server's CPU)", body = ErrorBody),
        (status = 409, description = "`in_fault`: the server is in fault", body = ErrorBody),
        (status = 413, description = "body over the size limit", body = ErrorBody),
        (status = 422, description = "`invalid_goal`: a malformed goal (as POST /api/goals); `unknown_payload`: an unknown payload; `invalid_preview`: `mass` out of range or with gripper actions, both `payload` and `mass`, an unknown `sensing`", body = ErrorBody)))]
pub async fn create(
    State(app): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody<Value>,
) -> Response {
    super::perform(&app, caller, Operation::preview(body)).await
}

/// The body of `POST /api/goals/preview` as the OpenAPI spec describes it:
/// a goal's body (either form of [`crate::goals::GoalBody`]) with the
/// preview's own fields added (`gains`, `payload`, and for one target
/// `mass`). Only the spec uses it; the schema is built from the goal's, so
/// the two cannot drift apart.
pub struct PreviewBody;

impl utoipa::PartialSchema for PreviewBody {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, Schema, SchemaType, Type};
        use utoipa::openapi::{Ref, RefOr};
        // Like the goal's own optional fields, each may be null (absent).
        let or_null = |t: Type| SchemaType::from_iter([t, Type::Null]);
        let with = |goal: RefOr<Schema>, mass: bool| -> RefOr<Schema> {
            let RefOr::T(Schema::Object(mut o)) = goal else {
                return goal;
            };
            o.properties.insert("gains".into(), {
                let mut r = Ref::from_schema_name("Gains");
                r.description = "Candidate gains: any subset of the gains object, merged as \
                                     PATCH /api/gains merges it"
                    .into();
                OneOfBuilder::new()
                    .item(ObjectBuilder::new().schema_type(Type::Null))
                    .item(RefOr::Ref(r))
                    .into()
            });
            o.properties.insert(
                "payload".into(),
                ObjectBuilder::new()
                    .schema_type(or_null(Type::String))
                    .description(Some(
                        "The reflector carries this payload of the cell (not with `mass`)",
                    ))
                    .into(),
            );
            o.properties.insert(
                "sensing".into(),
                ObjectBuilder::new()
                    .schema_type(or_null(Type::String))
                    .enum_values(Some([
                        serde_json::json!("noisy"),
                        serde_json::json!("exact"),
                        Value::Null,
                    ]))
                    .description(Some(
                        "`noisy` (default): the sensors' noise models and the estimator, as the \
                         loop runs; `exact`: the quick preview, the copy sensed exactly (again \
                         with the noise where it may decide the settle)",
                    ))
                    .into(),
            );
            if mass {
                o.properties.insert(
                    "mass".into(),
                    ObjectBuilder::new()
                        .schema_type(or_null(Type::Number))
                        .minimum(Some(0.0))
                        .maximum(Some(MAX_MASS_KG))
                        .description(Some(
                            "The reflector carries this mass, kg (not with `payload`)",
                        ))
                        .into(),
                );
            }
            RefOr::T(Schema::Object(o))
        };
        OneOfBuilder::new()
            .item(with(
                <crate::goals::TargetGoal as utoipa::PartialSchema>::schema(),
                true,
            ))
            .item(with(
                <crate::goals::WaypointsGoal as utoipa::PartialSchema>::schema(),
                false,
            ))
            .into()
    }
}

impl utoipa::ToSchema for PreviewBody {}

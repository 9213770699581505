//! Who asks: the tokens that make a role ([`Token`], [`Tokens`]), the role
//! ([`Role`]) an operation needs and a caller has, and the caller
//! ([`Caller`]). Every transport finds a caller's role here: REST and the
//! WebSocket from the bearer token, OPC UA from the session's identity.

use serde::Serialize;
use utoipa::ToSchema;

use super::error::ApiError;

/// The server's bearer token. Its `Debug` does not show it, so no log line
/// or panic message can.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl Token {
    /// A token; `None` for an empty string (an empty `CABLETWIN_TOKEN` means
    /// no token, not the empty one).
    pub fn new(token: impl Into<String>) -> Option<Self> {
        let t = token.into();
        (!t.is_empty()).then_some(Self(t))
    }

    /// Whether `given` is this token, in time independent of where they
    /// differ (`subtle`; only the length can show).
    pub fn matches(&self, given: &str) -> bool {
        use subtle::ConstantTimeEq;
        self.0.as_bytes().ct_eq(given.as_bytes()).into()
    }
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(<hidden>)")
    }
}

/// The server's tokens: the operator's (changes need it where it is set)
/// and the viewer's (reads and streams).
#[derive(Debug, Clone, Default)]
pub struct Tokens {
    /// The operator's, if any.
    pub operator: Option<Token>,
    /// The viewer's, if any.
    pub viewer: Option<Token>,
}

impl Tokens {
    /// The role of a request bearing `given` (both tokens compared, in
    /// constant time, whatever matches): everyone is the operator where the
    /// server has no token.
    pub fn role(&self, given: Option<&str>) -> Role {
        let Some(operator) = &self.operator else {
            return Role::Operator;
        };
        let Some(g) = given else {
            return Role::Anonymous;
        };
        let is_operator = operator.matches(g);
        let is_viewer = self.viewer.as_ref().is_some_and(|v| v.matches(g));
        if is_operator {
            Role::Operator
        } else if is_viewer {
            Role::Viewer
        } else {
            Role::Anonymous
        }
    }
}

/// Who a request is, by its token.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// May do everything: the operator's token, or any request where the
    /// server has no token.
    Operator,
    /// The viewer's token: reads and streams, changes nothing.
    Viewer,
    /// No token, or a wrong one, where the server has one: reads and streams.
    Anonymous,
}

impl Role {
    /// As the API and the audit write it.
    pub fn name(self) -> &'static str {
        match self {
            Role::Operator => "operator",
            Role::Viewer => "viewer",
            Role::Anonymous => "anonymous",
        }
    }

    /// The refusal of an operation that needs `needed`, if this role may
    /// not run it: 401 without a token (or with a wrong one), 403
    /// `forbidden_role` with the viewer's.
    pub fn may(self, needed: Role) -> Result<(), ApiError> {
        match (needed, self) {
            (_, Role::Operator) | (Role::Anonymous, _) | (Role::Viewer, Role::Viewer) => Ok(()),
            (_, Role::Viewer) => Err(ApiError::forbidden_role()),
            (_, Role::Anonymous) => Err(ApiError::unauthorized()),
        }
    }
}

/// Who asks: their role and their address (`unknown` where the transport
/// does not know it).
#[derive(Debug, Clone)]
pub struct Caller {
    /// The role.
    pub role: Role,
    /// The remote address, or `unknown`.
    pub remote: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_comparison() {
        let t = Token::new("secret").unwrap();
        assert!(t.matches("secret"));
        assert!(!t.matches("secreT"));
        assert!(!t.matches("secret2"));
        assert!(!t.matches("secre"));
        assert!(!t.matches(""));
        assert!(Token::new("").is_none());
    }

    #[test]
    fn token_is_never_printed() {
        let t = Token::new("hunter2").unwrap();
        assert!(!format!("{t:?} {:?}", Some(&t)).contains("hunter2"));
    }

    #[test]
    fn the_operator_may_everything_the_others_only_reads() {
        for needed in [Role::Operator, Role::Viewer, Role::Anonymous] {
            assert!(Role::Operator.may(needed).is_ok());
        }
        assert_eq!(
            Role::Viewer.may(Role::Operator).unwrap_err().code,
            "forbidden_role"
        );
        assert_eq!(
            Role::Anonymous.may(Role::Operator).unwrap_err().code,
            "unauthorized"
        );
        assert!(Role::Anonymous.may(Role::Anonymous).is_ok());
        assert!(Role::Viewer.may(Role::Viewer).is_ok());
        assert!(Role::Anonymous.may(Role::Viewer).is_err());
    }

    #[test]
    fn a_role_is_the_token_given() {
        let none = Tokens::default();
        assert_eq!(none.role(None), Role::Operator);
        let both = Tokens {
            operator: Token::new("op"),
            viewer: Token::new("view"),
        };
        assert_eq!(both.role(Some("op")), Role::Operator);
        assert_eq!(both.role(Some("view")), Role::Viewer);
        assert_eq!(both.role(Some("opx")), Role::Anonymous);
        assert_eq!(both.role(None), Role::Anonymous);
    }
}

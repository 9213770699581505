//! Security as OPC UA users expect it (docs/opcua.md, "Security"):
//!
//! - [`endpoints`]: security policy `None` only on a loopback address;
//!   `Basic256Sha256` with `Sign` and with `SignAndEncrypt` everywhere;
//! - [`ensure_certificate`]: the application instance certificate,
//!   self-signed, made at first start in the PKI folder and read from there
//!   after; client certificates are trusted by the files in its `trusted/`
//!   (an unknown one is refused and kept in `rejected/`);
//! - [`CellAuth`]: anonymous sessions browse, read and subscribe; with an
//!   operator token (`--token`) the methods that change something need a
//!   UserName identity whose password is that token (any user name),
//!   compared in constant time ([`Token::matches`]); without one, anonymous
//!   sessions may call them, as REST allows. Passwords are always sent
//!   encrypted with the server's certificate (`Basic256Sha256`), on a `None`
//!   endpoint too.

use std::net::IpAddr;
use std::path::{Path, PathBuf};

use async_trait::async_trait;
use opcua::crypto::{CertificateStore, SecurityPolicy, X509Data};
use opcua::server::authenticator::{
    user_pass_security_policy_id, AuthManager, Password, UserToken,
};
use opcua::server::{ServerEndpoint, ANONYMOUS_USER_TOKEN_ID};
use opcua::types::{
    Error, MessageSecurityMode, NodeId, StatusCode, UAString, UserTokenPolicy, UserTokenType,
};

use super::{APPLICATION_URI, ENDPOINT_PATH};
use crate::ops::Token;

/// The policy id of anonymous identity tokens (async-opcua checks a client's
/// anonymous token against this very string).
const POLICY_ID_ANONYMOUS: &str = "anonymous";

/// The user token an authenticated operator session carries.
pub const OPERATOR: &str = "operator";

/// How long the self-signed certificate made at first start is valid, days.
pub const CERTIFICATE_DAYS: u32 = 5 * 365;

/// The certificate's key size, bits.
pub const KEY_BITS: u32 = 2048;

/// The endpoints served on an address: `None` only on loopback, the
/// `Basic256Sha256` pair everywhere. Every endpoint has the same user token
/// policies ([`CellAuth::user_token_policies`]).
pub fn endpoints(ip: IpAddr) -> Vec<(&'static str, ServerEndpoint)> {
    let ids = [ANONYMOUS_USER_TOKEN_ID.to_string()];
    let mut list = Vec::new();
    if ip.is_loopback() {
        list.push(("none", ServerEndpoint::new_none(ENDPOINT_PATH, &ids)));
    }
    for (id, mode) in [
        ("basic256sha256_sign", MessageSecurityMode::Sign),
        (
            "basic256sha256_sign_encrypt",
            MessageSecurityMode::SignAndEncrypt,
        ),
    ] {
        let e = ServerEndpoint::new(ENDPOINT_PATH, SecurityPolicy::Basic256Sha256, mode, &ids);
        list.push((id, e));
    }
    for (_, e) in &mut list {
        // The password is encrypted with the server certificate whatever
        // the channel's policy (None, or Sign without encryption).
        e.password_security_policy = Some(SecurityPolicy::Basic256Sha256.to_string());
    }
    list
}

/// The host name the endpoint descriptions carry: the address itself, or
/// for an unspecified address (`0.0.0.0`, `[::]`) this machine's name.
pub fn host_name(ip: IpAddr) -> String {
    if ip.is_unspecified() {
        return X509Data::computer_hostnames()
            .into_iter()
            .next()
            .unwrap_or_else(|| "localhost".into());
    }
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

/// Makes the PKI folder's layout (`own/`, `private/`, `trusted/`,
/// `rejected/`) and the application certificate with its private key at
/// first start; after that checks both can be read. A certificate or key
/// that is there but unreadable stops the start: it is never replaced.
pub fn ensure_certificate(pki: &Path, host: &str) -> Result<(), PkiError> {
    let store = CertificateStore::new(pki);
    let unusable = |e: &dyn std::fmt::Display| PkiError::Unusable {
        pki: pki.to_path_buf(),
        reason: e.to_string(),
    };
    store.ensure_pki_path().map_err(|e| unusable(&e))?;
    let (cert, key) = (store.own_certificate_path(), store.own_private_key_path());
    match (cert.exists(), key.exists()) {
        (true, true) => {
            store.read_own_cert().map_err(|e| unusable(&e))?;
            store.read_own_pkey().map_err(|e| unusable(&e))?;
            Ok(())
        }
        (false, false) => {
            let data = X509Data {
                key_size: KEY_BITS,
                common_name: "cabletwin".into(),
                organization: "cabletwin".into(),
                organizational_unit: "cabletwin".into(),
                country: "DE".into(),
                state: "-".into(),
                alt_host_names: X509Data::alt_host_names(
                    APPLICATION_URI,
                    Some(vec![host.trim_matches(['[', ']']).to_string()]),
                    true,
                    true,
                    true,
                ),
                certificate_duration_days: CERTIFICATE_DAYS,
            };
            store
                .create_and_store_application_instance_cert(&data, false)
                .map_err(|e| PkiError::Unmade {
                    pki: pki.to_path_buf(),
                    reason: e.to_string(),
                })?;
            private_to_owner(&key)?;
            tracing::info!(
                "OPC UA: made the application certificate {} (self-signed, {CERTIFICATE_DAYS} days)",
                cert.display()
            );
            Ok(())
        }
        (true, false) | (false, true) => {
            let (there, missing) = if cert.exists() {
                (cert, key)
            } else {
                (key, cert)
            };
            Err(PkiError::HalfThere {
                pki: pki.to_path_buf(),
                there,
                missing,
            })
        }
    }
}

/// Why the OPC UA certificate store cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PkiError {
    /// The folder, the certificate or the key cannot be read (or made).
    #[error("--opcua-pki {}: {reason}", pki.display())]
    Unusable {
        /// The PKI folder.
        pki: PathBuf,
        /// What the store said.
        reason: String,
    },
    /// The certificate could not be made at first start.
    #[error("--opcua-pki {}: cannot make the certificate: {reason}", pki.display())]
    Unmade {
        /// The PKI folder.
        pki: PathBuf,
        /// What the store said.
        reason: String,
    },
    /// One of the certificate and its key is there without the other.
    #[error(
        "--opcua-pki {}: {} is there without {}; restore it, or remove both to make a new certificate",
        pki.display(),
        there.display(),
        missing.display()
    )]
    HalfThere {
        /// The PKI folder.
        pki: PathBuf,
        /// The file that is there.
        there: PathBuf,
        /// The file that is not.
        missing: PathBuf,
    },
    /// The private key's mode could not be set to 0600.
    #[error("{}: {cause}", key.display())]
    KeyMode {
        /// The key file.
        key: PathBuf,
        /// Why.
        cause: std::io::Error,
    },
}

#[cfg(unix)]
fn private_to_owner(key: &Path) -> Result<(), PkiError> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(key, std::fs::Permissions::from_mode(0o600)).map_err(|cause| {
        PkiError::KeyMode {
            key: key.to_path_buf(),
            cause,
        }
    })
}

#[cfg(not(unix))]
fn private_to_owner(_key: &Path) -> Result<(), PkiError> {
    Ok(())
}

/// Who may do what: anonymous sessions always; UserName sessions when the
/// server has an operator token and the password is that token. Methods
/// that change something are user-executable for anonymous sessions only
/// when there is no token.
pub struct CellAuth {
    token: Option<Token>,
}

impl CellAuth {
    /// With the operator token, if any.
    pub fn new(token: Option<Token>) -> Self {
        Self { token }
    }

    /// Whether a session of `user` may call a method that changes something.
    pub fn may_change(&self, user: &UserToken) -> bool {
        self.token.is_none() || user.0 == OPERATOR
    }
}

#[async_trait]
impl AuthManager for CellAuth {
    async fn authenticate_anonymous_token(&self, _endpoint: &ServerEndpoint) -> Result<(), Error> {
        Ok(())
    }

    async fn authenticate_username_identity_token(
        &self,
        _endpoint: &ServerEndpoint,
        _username: &str,
        password: &Password,
    ) -> Result<UserToken, Error> {
        match &self.token {
            Some(t) if t.matches(password.get()) => Ok(UserToken(OPERATOR.into())),
            Some(_) => Err(Error::new(
                StatusCode::BadUserAccessDenied,
                "wrong password: the password is the server's operator token (--token)",
            )),
            None => Err(Error::new(
                StatusCode::BadIdentityTokenRejected,
                "this server has no operator token: connect anonymously",
            )),
        }
    }

    fn is_user_executable(&self, token: &UserToken, method_id: &NodeId) -> bool {
        !super::nodes::changes_something(method_id) || self.may_change(token)
    }

    fn user_token_policies(&self, endpoint: &ServerEndpoint) -> Vec<UserTokenPolicy> {
        let mut policies = vec![UserTokenPolicy {
            policy_id: UAString::from(POLICY_ID_ANONYMOUS),
            token_type: UserTokenType::Anonymous,
            issued_token_type: UAString::null(),
            issuer_endpoint_url: UAString::null(),
            security_policy_uri: UAString::null(),
        }];
        if self.token.is_some() {
            policies.push(UserTokenPolicy {
                policy_id: user_pass_security_policy_id(endpoint),
                token_type: UserTokenType::UserName,
                issued_token_type: UAString::null(),
                issuer_endpoint_url: UAString::null(),
                // Said outright: a client encrypts the password with the
                // server's certificate even where the channel does not.
                security_policy_uri: UAString::from(endpoint.password_security_policy().to_uri()),
            });
        }
        policies
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn describe(e: &ServerEndpoint) -> (SecurityPolicy, MessageSecurityMode) {
        (e.security_policy(), e.message_security_mode())
    }

    #[test]
    fn none_only_on_loopback() {
        let on = |ip: &str| -> Vec<(SecurityPolicy, MessageSecurityMode)> {
            endpoints(ip.parse().unwrap())
                .iter()
                .map(|(_, e)| describe(e))
                .collect()
        };
        let secure = [
            (SecurityPolicy::Basic256Sha256, MessageSecurityMode::Sign),
            (
                SecurityPolicy::Basic256Sha256,
                MessageSecurityMode::SignAndEncrypt,
            ),
        ];
        for ip in ["127.0.0.1", "127.0.0.2", "::1"] {
            let got = on(ip);
            assert_eq!(
                got[0],
                (SecurityPolicy::None, MessageSecurityMode::None),
                "{ip}"
            );
            assert_eq!(got[1..], secure, "{ip}");
        }
        for ip in ["0.0.0.0", "192.0.2.7", "::", "2001:db8::1"] {
            assert_eq!(on(ip), secure, "{ip}");
        }
        for (_, e) in endpoints("127.0.0.1".parse().unwrap()) {
            assert_eq!(e.password_security_policy(), SecurityPolicy::Basic256Sha256);
        }
    }

    #[test]
    fn host_names() {
        assert_eq!(host_name("127.0.0.1".parse().unwrap()), "127.0.0.1");
        assert_eq!(host_name("::1".parse().unwrap()), "[::1]");
        assert!(!host_name("0.0.0.0".parse().unwrap()).is_empty());
    }

    fn anyone() -> ServerEndpoint {
        endpoints("127.0.0.1".parse().unwrap()).remove(0).1
    }

    #[tokio::test]
    async fn operator_password_is_the_token() {
        let auth = CellAuth::new(Token::new("s3cret"));
        let e = anyone();
        let ok = auth
            .authenticate_username_identity_token(&e, "anyone", &Password::new("s3cret".into()))
            .await
            .unwrap();
        assert_eq!(ok.0, OPERATOR);
        let wrong = auth
            .authenticate_username_identity_token(&e, "operator", &Password::new("s3creT".into()))
            .await
            .unwrap_err();
        assert_eq!(wrong.status(), StatusCode::BadUserAccessDenied);
        assert!(auth.authenticate_anonymous_token(&e).await.is_ok());
        let kinds: Vec<_> = auth
            .user_token_policies(&e)
            .iter()
            .map(|p| p.token_type)
            .collect();
        assert_eq!(kinds, [UserTokenType::Anonymous, UserTokenType::UserName]);
    }

    #[tokio::test]
    async fn no_token_no_user_names() {
        let auth = CellAuth::new(None);
        let e = anyone();
        assert!(auth
            .authenticate_username_identity_token(&e, "operator", &Password::new("x".into()))
            .await
            .is_err());
        assert_eq!(auth.user_token_policies(&e).len(), 1);
        let anonymous = UserToken(ANONYMOUS_USER_TOKEN_ID.into());
        assert!(auth.may_change(&anonymous));
    }

    #[test]
    fn anonymous_may_not_change_where_a_token_is_set() {
        let auth = CellAuth::new(Token::new("t"));
        let anonymous = UserToken(ANONYMOUS_USER_TOKEN_ID.into());
        let ns = 2;
        for (name, changes) in [
            ("MoveTo", true),
            ("Cancel", true),
            ("Stop", true),
            ("QuickStop", true),
            ("Recover", true),
            ("GoalStatus", false),
        ] {
            let id = super::super::node_id(ns, name);
            assert_eq!(auth.is_user_executable(&anonymous, &id), !changes, "{name}");
            assert!(auth.is_user_executable(&UserToken(OPERATOR.into()), &id));
        }
    }

    #[test]
    fn certificate_made_once_and_kept() {
        let dir = std::env::temp_dir().join(format!("cabletwin-pki-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        ensure_certificate(&dir, "127.0.0.1").unwrap();
        let cert = dir.join("own/cert.der");
        let first = std::fs::read(&cert).unwrap();
        for sub in ["trusted", "rejected"] {
            assert!(dir.join(sub).is_dir());
        }
        // Read, not remade.
        ensure_certificate(&dir, "127.0.0.1").unwrap();
        assert_eq!(std::fs::read(&cert).unwrap(), first);
        // Half of it missing: refused, nothing replaced.
        std::fs::remove_file(dir.join("private/private.pem")).unwrap();
        let e = ensure_certificate(&dir, "127.0.0.1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("without"), "{e}");
        assert_eq!(std::fs::read(&cert).unwrap(), first);
        // Damaged: refused.
        std::fs::write(&cert, b"not a certificate").unwrap();
        std::fs::write(dir.join("private/private.pem"), b"nor a key").unwrap();
        assert!(ensure_certificate(&dir, "127.0.0.1").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

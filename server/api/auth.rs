//! Who may use the studio: tokens, two roles, signed links (issue "Serving beyond loopback").
//!
//! | bind address | token files given | access |
//! |---|---|---|
//! | loopback (127.0.0.1, ::1) | none | open: everyone has the `full` role, as before |
//! | loopback | `--token-file` (and/or `--read-token-file`) | tokens |
//! | any other (0.0.0.0, a LAN address) | none | tokens, both generated at start (256 bits from the OS) and printed once as `http://HOST:PORT/?token=…` |
//! | any other | some | tokens (the missing one generated) |
//! | any other | `--allow-anonymous` | anonymous: everyone `full`, a warning at start and in `/api/health` |
//!
//! With tokens, every `/api/…` request needs one ([`check`], run before the body is read):
//! `Authorization: Bearer <token>`, or a signed link ([`Access::sign`]) for one exact
//! `GET` path until it expires. The `read` role may `GET` (view results, recordings, job
//! status); every other method needs `full`. Missing or wrong credentials → 401
//! `unauthorized`, a read token on a write → 403 `forbidden`; both are logged without the
//! token. Tokens are kept only as SHA-256 digests and compared in constant time; signed links
//! are HMAC-SHA256 over `GET\n{path}\n{expires}` with a key drawn at start, so a link cannot be
//! pointed at another path and dies at its expiry (and at a restart).

use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

/// What a caller may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// GET only: results, recordings, job status, examples, health.
    Read,
    /// Everything: design, run jobs, delete.
    Full,
}

impl Role {
    /// The role's name as printed and documented.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Read => "read",
            Role::Full => "full",
        }
    }
}

/// How long a signed link lives. Default 15 minutes.
pub const SIGNED_LINK_TTL: Duration = Duration::from_secs(15 * 60);

/// Shortest token accepted from a file.
pub const MIN_TOKEN_CHARS: usize = 32;

/// The access rule in force (module doc).
#[derive(Clone)]
pub enum Access {
    /// Loopback without token files: no token needed.
    Open,
    /// A non-loopback bind with `--allow-anonymous`: no token needed, loudly.
    Anonymous,
    /// Tokens required.
    Tokens(Box<Tokens>),
}

/// The digests of the two tokens and the signing key.
#[derive(Clone)]
pub struct Tokens {
    full: [u8; 32],
    read: [u8; 32],
    key: [u8; 32],
}

impl std::fmt::Debug for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the digests or the key.
        f.write_str(match self {
            Access::Open => "Access::Open",
            Access::Anonymous => "Access::Anonymous",
            Access::Tokens(_) => "Access::Tokens(..)",
        })
    }
}

/// What `serve` was asked for.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AccessSetup {
    /// `--token-file`: the full token.
    pub token_file: Option<PathBuf>,
    /// `--read-token-file`: the read token.
    pub read_token_file: Option<PathBuf>,
    /// `--allow-anonymous`.
    pub allow_anonymous: bool,
}

/// Where a token came from, for the start-up message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TokenSource {
    /// Generated now: the secret, to print once.
    Generated(String),
    /// Read from this file (not printed).
    File(PathBuf),
}

/// The decided access and what to tell the user at start.
#[derive(Debug, Clone)]
pub struct Decided {
    /// The rule.
    pub access: Access,
    /// Full and read tokens' sources (with tokens).
    pub full: Option<TokenSource>,
    /// The read token's source.
    pub read: Option<TokenSource>,
}

/// Why the server refuses to start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AuthError {
    /// A token file could not be read.
    #[error("cannot read the token file {path}: {reason}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        reason: String,
    },
    /// A token file is readable by group or others.
    #[error(
        "the token file {path} is readable by its group or by others (mode {mode:04o}); anyone on this machine could read the token: run `chmod 600 {path}` and start again"
    )]
    Exposed {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// A token is too short or holds non-printable characters.
    #[error(
        "the token in {path} is not usable: {why}; a token is one line of at least {MIN_TOKEN_CHARS} printable characters (e.g. `head -c 32 /dev/urandom | base64 > {path}`)"
    )]
    Weak {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// Both tokens are the same string: the read link would grant full access.
    #[error("the full and the read token are the same; give --read-token-file a different token")]
    SameTokens,
    /// `--allow-anonymous` together with token files.
    #[error("--allow-anonymous contradicts --token-file / --read-token-file: drop one")]
    Contradiction,
    /// The OS gave no randomness.
    #[error("cannot draw a random token from the OS: {0}")]
    NoRandomness(String),
}

/// Why a request is refused ([`check`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// No credentials, a wrong token or a bad / expired link (401).
    Unauthorized(String),
    /// A read token on a method that needs full (403).
    Forbidden(String),
}

impl Access {
    /// The rule for a bind to `ip` (module doc), reading token files as needed.
    pub fn decide(ip: IpAddr, setup: &AccessSetup) -> Result<Decided, AuthError> {
        let files = setup.token_file.is_some() || setup.read_token_file.is_some();
        if setup.allow_anonymous && files {
            return Err(AuthError::Contradiction);
        }
        if !files && (ip.is_loopback() || setup.allow_anonymous) {
            let access = if ip.is_loopback() { Access::Open } else { Access::Anonymous };
            return Ok(Decided { access, full: None, read: None });
        }
        let (full_secret, full) = token_from(setup.token_file.as_deref())?;
        let (read_secret, read) = token_from(setup.read_token_file.as_deref())?;
        if full_secret == read_secret {
            return Err(AuthError::SameTokens);
        }
        let mut key = [0u8; 32];
        getrandom::fill(&mut key).map_err(|e| AuthError::NoRandomness(e.to_string()))?;
        let tokens = Tokens { full: digest(&full_secret), read: digest(&read_secret), key };
        Ok(Decided { access: Access::Tokens(Box::new(tokens)), full: Some(full), read: Some(read) })
    }

    /// Tokens with the given secrets and a fresh key (for tests and embedding).
    pub fn with_tokens(full: &str, read: &str) -> Result<Access, AuthError> {
        if full == read {
            return Err(AuthError::SameTokens);
        }
        let mut key = [0u8; 32];
        getrandom::fill(&mut key).map_err(|e| AuthError::NoRandomness(e.to_string()))?;
        Ok(Access::Tokens(Box::new(Tokens { full: digest(full), read: digest(read), key })))
    }

    /// Whether requests need a token.
    pub fn requires_token(&self) -> bool {
        matches!(self, Access::Tokens(_))
    }

    /// A signed link to `GET path` valid for `ttl` from now (`None` when no token is in force:
    /// the plain path works then).
    pub fn sign(&self, path: &str, ttl: Duration) -> Option<String> {
        let Access::Tokens(t) = self else { return None };
        let expires = unix_now().saturating_add(ttl.as_secs().max(1));
        Some(format!("{path}?expires={expires}&sig={}", hex(&t.mac(path, expires))))
    }

    /// The role of a request, or why it is refused: `method`, `path`, its query and its
    /// `Authorization` header. Open and anonymous access grant `full` to everyone.
    pub fn check(
        &self,
        method: &str,
        path: &str,
        query: Option<&str>,
        authorization: Option<&str>,
    ) -> Result<Role, Refusal> {
        let Access::Tokens(t) = self else { return Ok(Role::Full) };
        let role = match authorization {
            Some(h) => {
                // The scheme is case-insensitive (RFC 9110 §11.1).
                let secret = h
                    .split_once(' ')
                    .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
                    .map(|(_, t)| t.trim());
                let Some(secret) = secret else {
                    return Err(Refusal::Unauthorized("the Authorization header is not `Bearer <token>`".into()));
                };
                let d = digest(secret);
                // Both comparisons run, so the time does not tell which token matched.
                let (is_full, is_read) = (d.ct_eq(&t.full), d.ct_eq(&t.read));
                if bool::from(is_full) {
                    Role::Full
                } else if bool::from(is_read) {
                    Role::Read
                } else {
                    return Err(Refusal::Unauthorized("the token is not valid for this studio".into()));
                }
            }
            None => match signed(query) {
                Some((expires, sig)) => {
                    if method != "GET" && method != "HEAD" {
                        return Err(Refusal::Unauthorized("a signed link is good for GET only".into()));
                    }
                    if !t.verify(path, expires, &sig) {
                        return Err(Refusal::Unauthorized(
                            "the signed link does not match this path (or was made by another run of the studio)"
                                .into(),
                        ));
                    }
                    if expires < unix_now() {
                        return Err(Refusal::Unauthorized(
                            "the signed link has expired: reload the result for a fresh one".into(),
                        ));
                    }
                    Role::Read
                }
                None => {
                    return Err(Refusal::Unauthorized(
                        "this studio needs a token: send `Authorization: Bearer <token>` (the URL printed at start carries it as ?token=…)".into(),
                    ));
                }
            },
        };
        if role == Role::Read && method != "GET" && method != "HEAD" {
            return Err(Refusal::Forbidden(format!(
                "the read-only token may view (GET) but not {method} {path}: that needs the full token"
            )));
        }
        Ok(role)
    }
}

impl Tokens {
    fn mac(&self, path: &str, expires: u64) -> Vec<u8> {
        let mut m = Self::hmac(&self.key);
        m.update(format!("GET\n{path}\n{expires}").as_bytes());
        m.finalize().into_bytes().to_vec()
    }

    fn verify(&self, path: &str, expires: u64, sig: &[u8]) -> bool {
        let mut m = Self::hmac(&self.key);
        m.update(format!("GET\n{path}\n{expires}").as_bytes());
        m.verify_slice(sig).is_ok()
    }

    fn hmac(key: &[u8; 32]) -> Hmac<Sha256> {
        // HMAC takes a key of any length; 32 bytes cannot fail.
        match <Hmac<Sha256> as Mac>::new_from_slice(key) {
            Ok(m) => m,
            Err(_) => unreachable!("HMAC-SHA256 accepts any key length"),
        }
    }
}

/// `expires` and `sig` of a signed link's query.
fn signed(query: Option<&str>) -> Option<(u64, Vec<u8>)> {
    let (mut expires, mut sig) = (None, None);
    for pair in query?.split('&') {
        match pair.split_once('=') {
            Some(("expires", v)) => expires = v.parse().ok(),
            Some(("sig", v)) => sig = unhex(v),
            _ => {}
        }
    }
    Some((expires?, sig?))
}

/// A token read from `path` (checked), or a generated one.
fn token_from(path: Option<&Path>) -> Result<(String, TokenSource), AuthError> {
    match path {
        Some(p) => Ok((read_token_file(p)?, TokenSource::File(p.to_path_buf()))),
        None => {
            let mut bytes = [0u8; 32];
            getrandom::fill(&mut bytes).map_err(|e| AuthError::NoRandomness(e.to_string()))?;
            let secret = hex(&bytes);
            Ok((secret.clone(), TokenSource::Generated(secret)))
        }
    }
}

/// The token in a file: no group or world permissions, content trimmed, ≥ 32 printable
/// characters.
pub fn read_token_file(path: &Path) -> Result<String, AuthError> {
    let unreadable = |e: std::io::Error| AuthError::Unreadable { path: path.to_path_buf(), reason: e.to_string() };
    let meta = std::fs::metadata(path).map_err(unreadable)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(AuthError::Exposed { path: path.to_path_buf(), mode });
        }
    }
    #[cfg(not(unix))]
    let _ = meta;
    let text = std::fs::read_to_string(path).map_err(unreadable)?;
    let token = text.trim();
    let weak = |why: String| AuthError::Weak { path: path.to_path_buf(), why };
    if let Some(c) = token.chars().find(|c| c.is_control() || c.is_whitespace()) {
        return Err(weak(format!("it holds the non-printable or blank character {c:?}")));
    }
    if token.chars().count() < MIN_TOKEN_CHARS {
        return Err(weak(format!("it has {} characters", token.chars().count())));
    }
    Ok(token.to_owned())
}

fn digest(secret: &str) -> [u8; 32] {
    Sha256::digest(secret.as_bytes()).into()
}

fn unix_now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(2 * bytes.len());
    for b in bytes {
        s.push(DIGITS[usize::from(b >> 4)] as char);
        s.push(DIGITS[usize::from(b & 15)] as char);
    }
    s
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const FULL: &str = "full-token-0123456789abcdef0123456789";
    const READ: &str = "read-token-0123456789abcdef0123456789";

    #[test]
    fn loopback_is_open_and_a_wildcard_bind_needs_tokens() {
        let none = AccessSetup::default();
        let d = Access::decide("127.0.0.1".parse().unwrap(), &none).unwrap();
        assert!(matches!(d.access, Access::Open));
        let d = Access::decide("::1".parse().unwrap(), &none).unwrap();
        assert!(matches!(d.access, Access::Open));
        let d = Access::decide("0.0.0.0".parse().unwrap(), &none).unwrap();
        assert!(d.access.requires_token());
        let (Some(TokenSource::Generated(f)), Some(TokenSource::Generated(r))) = (&d.full, &d.read) else {
            panic!("both tokens generated")
        };
        // 256 bits as hex; the two differ.
        assert!(f.len() == 64 && r.len() == 64 && f != r);
        assert_eq!(d.access.check("GET", "/api/health", None, Some(&format!("Bearer {f}"))), Ok(Role::Full));
        assert_eq!(d.access.check("GET", "/api/health", None, Some(&format!("Bearer {r}"))), Ok(Role::Read));
        let anon = AccessSetup { allow_anonymous: true, ..Default::default() };
        assert!(matches!(Access::decide("0.0.0.0".parse().unwrap(), &anon).unwrap().access, Access::Anonymous));
    }

    #[test]
    fn roles_and_refusals() {
        let a = Access::with_tokens(FULL, READ).unwrap();
        let bearer = |t: &str| format!("Bearer {t}");
        assert_eq!(a.check("POST", "/api/jobs", None, Some(&bearer(FULL))), Ok(Role::Full));
        assert!(matches!(a.check("POST", "/api/jobs", None, Some(&bearer(READ))), Err(Refusal::Forbidden(_))));
        assert!(matches!(a.check("GET", "/api/jobs/x", None, None), Err(Refusal::Unauthorized(_))));
        assert!(matches!(a.check("GET", "/api/jobs/x", None, Some("Bearer nope")), Err(Refusal::Unauthorized(_))));
        assert!(matches!(a.check("GET", "/api/jobs/x", None, Some(FULL)), Err(Refusal::Unauthorized(_))));
        assert_eq!(Access::Open.check("DELETE", "/api/x", None, None), Ok(Role::Full));
        // The scheme is case-insensitive.
        assert_eq!(a.check("GET", "/api/x", None, Some(&format!("bearer {FULL}"))), Ok(Role::Full));
    }

    #[test]
    fn a_signed_link_is_bound_to_its_path_and_expires() {
        let a = Access::with_tokens(FULL, READ).unwrap();
        let link = a.sign("/api/recordings/aa", SIGNED_LINK_TTL).unwrap();
        let (path, query) = link.split_once('?').unwrap();
        assert_eq!(a.check("GET", path, Some(query), None), Ok(Role::Read));
        assert!(a.check("GET", "/api/recordings/ab", Some(query), None).is_err());
        assert!(a.check("POST", path, Some(query), None).is_err());
        // Another expiry with the same signature is rejected (the expiry is signed).
        let (_, sig) = query.split_once("&sig=").unwrap();
        let later = format!("expires={}&sig={sig}", unix_now() + 10 * 365 * 86400);
        assert!(a.check("GET", path, Some(&later), None).is_err());
        // A link made to expire in the past: the right signature, but expired.
        let Access::Tokens(t) = &a else { unreachable!() };
        let past = unix_now() - 1;
        let old = format!("expires={past}&sig={}", hex(&t.mac(path, past)));
        assert_eq!(
            a.check("GET", path, Some(&old), None),
            Err(Refusal::Unauthorized("the signed link has expired: reload the result for a fresh one".into()))
        );
        // A link of another run of the studio (another key) does not open this one.
        let b = Access::with_tokens(FULL, READ).unwrap();
        assert!(b.check("GET", path, Some(query), None).is_err());
        assert_eq!(Access::Open.sign(path, SIGNED_LINK_TTL), None);
    }

    #[test]
    fn token_files_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("token");
        std::fs::write(&p, format!("  {FULL}\n")).unwrap();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
            let e = read_token_file(&p).unwrap_err();
            assert!(matches!(e, AuthError::Exposed { mode: 0o644, .. }), "{e}");
            assert!(e.to_string().contains("chmod 600"));
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        }
        assert_eq!(read_token_file(&p).unwrap(), FULL);
        std::fs::write(&p, "short").unwrap();
        assert!(matches!(read_token_file(&p), Err(AuthError::Weak { .. })));
        std::fs::write(&p, "a b c d e f g h i j k l m n o p q r s t u v").unwrap();
        assert!(matches!(read_token_file(&p), Err(AuthError::Weak { .. })));
    }
}

//! Accounts and access (issue 11, `spec/ACCESS.md`), test by test along the OWASP API
//! Security Top 10 (2023): object level (API1), authentication (API2), property level
//! (API3), resource consumption (API4), function level (API5), misconfiguration (API8),
//! inventory (API9), and CSRF, idempotency keys, the audit log and the first start.

use std::time::Duration;

use base64::Engine;
use reqwest::Method;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::fixtures::{error_fields, id_of, long_scenario, short_scenario};
use crate::harness::client::{Answer, SESSION_COOKIE};
use crate::harness::{Api, TestApp, TestDb, TestServer, create_token, csdlab_bin, workspace_root};

const PASSWORD: &str = "correct horse battery staple";

/// Asserts a 401 problem that tells the client to authenticate with a bearer token.
fn assert_unauthenticated(answer: Answer) -> Value {
    let challenge = answer
        .header_opt("www-authenticate")
        .map(str::to_string)
        .unwrap_or_else(|| panic!("{}: a 401 without WWW-Authenticate", answer.request()));
    let request = answer.request().to_string();
    let problem = answer.expect_problem(401);
    assert!(
        challenge.starts_with("Bearer"),
        "{request}: WWW-Authenticate: {challenge}"
    );
    problem
}

/// Asserts a 403 problem whose detail mentions `missing` (what the caller lacks).
fn assert_forbidden(answer: Answer, missing: &str) -> Value {
    let request = answer.request().to_string();
    let problem = answer.expect_problem(403);
    assert!(
        problem["detail"].as_str().unwrap().contains(missing),
        "{request}: the detail says {missing:?} is missing: {problem}"
    );
    problem
}

/// A scenario archive body.
fn scenario_body(name: &str) -> Value {
    json!({ "name": name, "scenario": short_scenario(0.1) })
}

/// The items of a listing answer (`{"items": [...]}`), which must be 200.
async fn items(answer: Answer) -> Vec<Value> {
    let page = answer.expect(200);
    page["items"]
        .as_array()
        .unwrap_or_else(|| panic!("a listing has items: {page}"))
        .clone()
}

/// `n` random bytes from the kernel.
fn random_bytes(n: usize) -> Vec<u8> {
    use std::io::Read;
    let mut bytes = vec![0; n];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .expect("read /dev/urandom");
    bytes
}

/// CRC-32 (IEEE, as zlib computes it) of `data`.
fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in data {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// Random tokens of exactly the documented shape, `csdlab_<43 base64url><8 hex crc32>`,
/// with the checksum over the secret, over the prefix and the secret, and wrong: none
/// was ever issued.
fn random_well_formed_tokens() -> Vec<String> {
    let secret = base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(random_bytes(32));
    assert_eq!(secret.len(), 43);
    let prefixed = format!("csdlab_{secret}");
    vec![
        format!("{prefixed}{:08x}", crc32(secret.as_bytes())),
        format!("{prefixed}{:08x}", crc32(prefixed.as_bytes())),
        format!("{prefixed}{:08x}", !crc32(secret.as_bytes())),
    ]
}

fn contains(haystack: &[u8], needle: &[u8]) -> bool {
    haystack.windows(needle.len()).any(|w| w == needle)
}

/// A request with only the session cookie `cookie` (a page-less, cross-site POST as a
/// browser would send it), shaped further by `build`.
fn with_cookie(cookie: &str) -> impl Fn(reqwest::RequestBuilder) -> reqwest::RequestBuilder {
    let cookie = format!("{SESSION_COOKIE}={cookie}");
    move |r| r.header("cookie", cookie.clone())
}

#[tokio::test]
async fn api1_object_level_private_scenarios_grants_and_other_users_jobs() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let alice = app.user("alice", "editor").await;
    let bob = app.user("bob", "editor").await;

    // A private scenario does not exist for anyone but its owner, grantees and admins.
    let private = alice
        .archive()
        .create(&scenario_body("Alice private"))
        .await
        .expect(201);
    let private_id = id_of(&private);
    assert_eq!(private["owner"], "alice", "{private}");
    assert_eq!(
        private["visibility"], "team",
        "team is the default: {private}"
    );
    assert_eq!(private["grants"], json!([]), "{private}");
    assert_eq!(private["my_access"], "manage", "{private}");
    let access = alice
        .archive()
        .set_access(
            &private_id,
            &json!({ "visibility": "private", "grants": [] }),
        )
        .await
        .expect(200);
    assert_eq!(access, json!({ "visibility": "private", "grants": [] }));

    bob.archive().get(&private_id).await.expect_problem(404);
    bob.archive()
        .version(&private_id, 1)
        .await
        .expect_problem(404);
    bob.archive()
        .versions(&private_id)
        .await
        .expect_problem(404);
    bob.archive().export(&private_id).await.expect_problem(404);
    bob.archive()
        .diff(&private_id, 1, 1)
        .await
        .expect_problem(404);
    bob.archive()
        .put(&private_id, &scenario_body("Bob was here"))
        .await
        .expect_problem(404);
    bob.archive().delete(&private_id).await.expect_problem(404);
    bob.archive()
        .set_access(&private_id, &json!({ "visibility": "team", "grants": [] }))
        .await
        .expect_problem(404);
    let listed = bob.archive().list_all("", 100).await;
    assert!(
        listed.iter().all(|s| s["id"] != private_id.as_str()),
        "a private scenario is not listed to others: {listed:?}"
    );
    // Running it as a job answers as for a scenario that does not exist.
    let missing = bob
        .jobs()
        .submit(&json!({ "scenario_id": "01a272a1-0000-7000-8000-000000000000" }))
        .await;
    let missing_status = missing.status();
    let missing = missing.expect_problem(missing_status);
    let hidden = bob
        .jobs()
        .submit(&json!({ "scenario_id": private_id }))
        .await
        .expect_problem(missing_status);
    assert_eq!(error_fields(&hidden), error_fields(&missing), "{hidden}");
    let admin_view = app.archive().get(&private_id).await.expect(200);
    assert_eq!(
        admin_view["my_access"], "manage",
        "admins manage everything"
    );
    assert!(
        alice.archive().list_all("", 100).await.len() == 1,
        "the owner lists it"
    );

    // A team scenario: readable by everyone, writable by its owner and grantees only.
    let team = alice
        .archive()
        .create(&scenario_body("Alice team"))
        .await
        .expect(201);
    let team_id = id_of(&team);
    let seen = bob.archive().get(&team_id).await.expect(200);
    assert_eq!(seen["my_access"], "read", "{seen}");
    assert_forbidden(
        bob.archive()
            .put(&team_id, &scenario_body("Alice team"))
            .await,
        "edit",
    );
    assert_forbidden(bob.archive().delete(&team_id).await, "manage");
    assert_forbidden(
        bob.archive()
            .set_access(
                &team_id,
                &json!({ "visibility": "team", "grants": [{ "user": "bob", "level": "manage" }] }),
            )
            .await,
        "manage",
    );
    let history = bob.archive().versions(&team_id).await.expect(200);
    assert_eq!(history["items"].as_array().unwrap().len(), 1, "no version");

    // An edit grant lets bob write versions, not rename or delete.
    let grants = json!([{ "user": "bob", "level": "edit" }]);
    let access = alice
        .archive()
        .set_access(&team_id, &json!({ "visibility": "team", "grants": grants }))
        .await
        .expect(200);
    assert_eq!(access, json!({ "visibility": "team", "grants": grants }));
    let seen = bob.archive().get(&team_id).await.expect(200);
    assert_eq!(seen["my_access"], "edit", "{seen}");
    assert_eq!(seen["grants"], grants, "{seen}");
    let mut edited = scenario_body("Alice team");
    edited["scenario"] = short_scenario(0.2);
    let v2 = bob.archive().put(&team_id, &edited).await.expect(201);
    assert_eq!(
        (v2["version"].as_i64(), v2["author"].as_str()),
        (Some(2), Some("bob"))
    );
    assert_eq!(v2["owner"], "alice", "a version does not change the owner");
    assert_forbidden(
        bob.archive()
            .put(&team_id, &scenario_body("Bob's now"))
            .await,
        "manage",
    );
    assert_forbidden(bob.archive().delete(&team_id).await, "manage");

    // A read grant opens a private scenario to bob, for reading only.
    alice
        .archive()
        .set_access(
            &private_id,
            &json!({ "visibility": "private", "grants": [{ "user": "bob", "level": "read" }] }),
        )
        .await
        .expect(200);
    let seen = bob.archive().get(&private_id).await.expect(200);
    assert_eq!(seen["my_access"], "read", "{seen}");
    assert_forbidden(
        bob.archive()
            .put(&private_id, &scenario_body("Alice private"))
            .await,
        "edit",
    );

    // A grant to someone who does not exist is refused, and changes nothing.
    let unknown = alice
        .archive()
        .set_access(
            &team_id,
            &json!({ "visibility": "private", "grants": [{ "user": "nobody", "level": "read" }] }),
        )
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&unknown), ["grants[0].user"], "{unknown}");
    let kept = alice.archive().get(&team_id).await.expect(200);
    assert_eq!(
        (kept["visibility"].clone(), kept["grants"].clone()),
        (json!("team"), grants)
    );

    // Jobs: everyone reads them; only the owner or an admin cancels or deletes one.
    let job = alice.jobs().submit_scenario(long_scenario()).await;
    let seen = bob.jobs().get(&job).await.expect(200);
    assert_eq!(seen["owner"], "alice", "{seen}");
    assert_forbidden(bob.jobs().cancel(&job).await, "");
    assert_forbidden(bob.jobs().delete(&job).await, "");
    let still = alice.jobs().get(&job).await.expect(200);
    assert!(
        ["queued", "running"].contains(&still["status"].as_str().unwrap()),
        "bob's cancel did nothing: {still}"
    );
    let cancelled = alice.jobs().cancel(&job).await.expect(200);
    assert_eq!(cancelled["status"], "cancelled");
    assert_forbidden(bob.jobs().delete(&job).await, "");
    assert_eq!(app.jobs().delete(&job).await.status(), 204, "an admin may");
}

#[tokio::test]
async fn api2_missing_malformed_wrong_expired_and_revoked_credentials_are_401() {
    let app = TestApp::spawn(&[]).await;
    let nobody = app.anonymous();

    for path in [
        "/api/v1/jobs",
        "/api/v1/scenarios",
        "/api/v1/me",
        "/api/v1/tokens",
    ] {
        assert_unauthenticated(nobody.get(path).await);
    }
    assert_unauthenticated(
        nobody
            .jobs()
            .submit(&json!({ "scenario": short_scenario(0.1) }))
            .await,
    );

    let real = app
        .token()
        .expect("the harness authenticates by token")
        .to_string();
    let mut tampered = real.clone().into_bytes();
    let i = "csdlab_".len() + 5;
    tampered[i] = if tampered[i] == b'A' { b'B' } else { b'A' };
    let tampered = String::from_utf8(tampered).unwrap();
    let mut bad = vec![
        "Bearer".to_string(),
        "Bearer ".to_string(),
        "Bearer nope".to_string(),
        "Bearer csdlab_".to_string(),
        format!("Bearer {}", &real[..real.len() - 1]),
        format!("Bearer {real}x"),
        format!("Bearer {tampered}"),
        format!(
            "Basic {}",
            base64::engine::general_purpose::STANDARD.encode("tester:x")
        ),
        real.clone(),
    ];
    bad.extend(
        random_well_formed_tokens()
            .iter()
            .map(|t| format!("Bearer {t}")),
    );
    for authorization in &bad {
        let answer = nobody
            .send(Method::GET, "/api/v1/me", |r| {
                r.header("authorization", authorization.as_str())
            })
            .await;
        assert_eq!(answer.status(), 401, "Authorization: {authorization}");
        assert_unauthenticated(answer);
    }
    // The real token still works, and says whose it is.
    let me = app.me().await;
    assert_eq!(
        (
            me["user"].as_str(),
            me["role"].as_str(),
            me["auth"].as_str()
        ),
        (Some("tester"), Some("admin"), Some("token"))
    );
    assert!(
        me["csrf_token"].is_null(),
        "no CSRF token for a bearer: {me}"
    );

    // An expired token (valid for zero days) is refused.
    let db = app.db.clone();
    let expired = tokio::task::spawn_blocking(move || {
        create_token(&db, "old", "editor", &["--expires-days", "0"])
    })
    .await
    .unwrap();
    assert_unauthenticated(app.with_token(&expired).get("/api/v1/me").await);

    // A revoked token is refused at once.
    let created = app
        .post_json(
            "/api/v1/tokens",
            &json!({ "name": "short-lived", "expires_in_days": 1 }),
        )
        .await
        .expect(201);
    let secret = created["token"].as_str().expect("the secret, shown once");
    assert!(secret.starts_with("csdlab_"), "{created}");
    assert_eq!(created["user"], "tester");
    let short = app.with_token(secret);
    assert_eq!(short.me().await["user"], "tester");
    let revoked = app
        .delete(&format!("/api/v1/tokens/{}", id_of(&created)))
        .await;
    assert_eq!(revoked.status(), 204, "{}", revoked.text());
    assert_unauthenticated(short.get("/api/v1/me").await);
    assert_unauthenticated(
        short
            .jobs()
            .submit(&json!({ "scenario": short_scenario(0.1) }))
            .await,
    );
    assert!(
        app.jobs().list_all("", 100).await.is_empty(),
        "no job was made"
    );
}

#[tokio::test]
async fn api2_tokens_are_listed_without_secrets_and_revoked_by_their_owner_or_an_admin() {
    let app = TestApp::spawn(&[]).await;
    let bob = app.user("bob", "editor").await;
    let ci = app
        .post_json(
            "/api/v1/tokens",
            &json!({ "name": "ci", "expires_in_days": 30 }),
        )
        .await
        .expect(201);
    for key in [
        "id",
        "name",
        "user",
        "created_at",
        "expires_at",
        "last_used_at",
        "token",
    ] {
        assert!(ci.get(key).is_some(), "{key} in {ci}");
    }
    assert!(ci["expires_at"].is_string(), "{ci}");
    let ci_secret = ci["token"].as_str().unwrap().to_string();

    let mine = items(app.get("/api/v1/tokens").await).await;
    let names: Vec<&str> = mine.iter().map(|t| t["name"].as_str().unwrap()).collect();
    assert!(names.contains(&"ci") && names.contains(&"e2e"), "{names:?}");
    assert!(
        mine.iter()
            .all(|t| t["user"] == "tester" && t.get("token").is_none())
    );
    let listing = app.get("/api/v1/tokens").await.text();
    assert!(
        !listing.contains(&ci_secret[7..]),
        "a listing shows no secret"
    );
    let e2e = mine.iter().find(|t| t["name"] == "e2e").unwrap();
    assert!(
        e2e["last_used_at"].is_string(),
        "the harness's token was used: {e2e}"
    );

    // Bob sees only his own, cannot revoke tester's, and an admin sees and revokes his.
    let his = items(bob.get("/api/v1/tokens").await).await;
    assert!(
        !his.is_empty() && his.iter().all(|t| t["user"] == "bob"),
        "{his:?}"
    );
    let refused = bob.delete(&format!("/api/v1/tokens/{}", id_of(&ci))).await;
    assert!(
        [403, 404].contains(&refused.status()),
        "bob cannot revoke tester's token: {}",
        refused.text()
    );
    assert_eq!(app.with_token(&ci_secret).me().await["user"], "tester");
    assert_forbidden(bob.get("/api/v1/tokens?user=tester").await, "admin");
    let by_admin = items(app.get("/api/v1/tokens?user=bob").await).await;
    assert_eq!(
        by_admin.iter().map(id_of).collect::<Vec<_>>(),
        his.iter().map(id_of).collect::<Vec<_>>()
    );
    let revoked = app
        .delete(&format!("/api/v1/tokens/{}", id_of(&his[0])))
        .await;
    assert_eq!(revoked.status(), 204, "{}", revoked.text());
    assert_unauthenticated(bob.get("/api/v1/me").await);
}

#[tokio::test]
async fn api2_no_token_or_password_is_stored_in_plaintext() {
    let app = TestApp::spawn(&[]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    let alice = app.login("alice", PASSWORD).await;
    let made = alice
        .post_json("/api/v1/tokens", &json!({ "name": "laptop" }))
        .await
        .expect(201);
    let api_token = made["token"].as_str().unwrap().to_string();
    let bob = app.user("bob", "viewer").await;
    let cli_token = bob.token().unwrap().to_string();
    // Use them all, so that anything the server writes on use is written.
    assert_eq!(app.me().await["user"], "tester");
    assert_eq!(app.with_token(&api_token).me().await["user"], "alice");
    assert_eq!(bob.me().await["user"], "bob");

    let files = app.db.contents();
    assert!(files.iter().any(|(_, bytes)| !bytes.is_empty()));
    let (cookie, _) = alice.session().unwrap();
    let secrets = [
        ("the admin's token", app.token().unwrap()),
        ("an API-made token", api_token.as_str()),
        ("a CLI-made token", cli_token.as_str()),
        ("a session cookie", cookie),
        ("a password", PASSWORD),
    ];
    for (what, secret) in secrets {
        // The token without its prefix and checksum: its secret part alone.
        let core = secret
            .strip_prefix("csdlab_")
            .map_or(secret, |rest| &rest[..rest.len().min(43)]);
        for (path, bytes) in &files {
            assert!(
                !contains(bytes, core.as_bytes()),
                "{what} is stored in plaintext in {path}"
            );
        }
    }
}

#[tokio::test]
async fn api2_repeated_bad_logins_are_rate_limited_with_retry_after() {
    let app = TestApp::spawn(&[]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    let nobody = app.anonymous();
    let mut statuses = Vec::new();
    let mut retry_after = None;
    for _ in 0..20 {
        let answer = nobody
            .post_json(
                "/api/v1/login",
                &json!({ "user": "alice", "password": "guess" }),
            )
            .await;
        let status = answer.status();
        statuses.push(status);
        if status == 429 {
            retry_after = answer.header_opt("retry-after").map(str::to_string);
            answer.expect_problem(429);
        } else {
            assert!(answer.set_cookie(SESSION_COOKIE).is_none(), "no session");
            answer.expect_problem(401);
        }
    }
    assert_eq!(statuses[0], 401, "{statuses:?}");
    let first_limited = statuses
        .iter()
        .position(|&s| s == 429)
        .unwrap_or_else(|| panic!("20 bad logins and never a 429: {statuses:?}"));
    assert!(
        first_limited <= 10,
        "at most 10 attempts a minute: {statuses:?}"
    );
    assert!(
        statuses[first_limited..].iter().all(|&s| s == 429),
        "once limited, limited: {statuses:?}"
    );
    let retry: u64 = retry_after
        .expect("a 429 carries Retry-After")
        .parse()
        .expect("Retry-After in seconds");
    assert!((1..=60).contains(&retry), "{retry}");
}

#[tokio::test]
async fn api2_a_login_sets_a_strict_http_only_cookie_and_logout_ends_it_at_once() {
    let app = TestApp::spawn(&[]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    let nobody = app.anonymous();

    // A wrong password and an unknown user look the same.
    let wrong = nobody
        .post_json(
            "/api/v1/login",
            &json!({ "user": "alice", "password": "guess" }),
        )
        .await
        .expect_problem(401);
    let unknown = nobody
        .post_json(
            "/api/v1/login",
            &json!({ "user": "mallory", "password": "guess" }),
        )
        .await
        .expect_problem(401);
    assert_eq!(wrong["detail"], unknown["detail"], "no user enumeration");

    let answer = nobody
        .post_json(
            "/api/v1/login",
            &json!({ "user": "alice", "password": PASSWORD }),
        )
        .await;
    let cookie = answer
        .set_cookie(SESSION_COOKIE)
        .expect("a login sets the session cookie");
    for attribute in ["HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(cookie.has(attribute), "{attribute} in {cookie:?}");
    }
    assert!(
        !cookie.has("Secure"),
        "not Secure on plain http: {cookie:?}"
    );
    assert!(cookie.value.len() >= 20, "{cookie:?}");
    let body = answer.expect(200);
    assert_eq!(
        (
            body["user"].as_str(),
            body["role"].as_str(),
            body["auth"].as_str()
        ),
        (Some("alice"), Some("editor"), Some("session")),
        "{body}"
    );
    let csrf = body["csrf_token"]
        .as_str()
        .expect("a CSRF token")
        .to_string();
    let alice = app.with_session(&cookie.value, &csrf);

    // The cookie alone authenticates a read; with the CSRF token and origin, a write.
    let me = nobody
        .send(Method::GET, "/api/v1/me", with_cookie(&cookie.value))
        .await
        .expect(200);
    assert_eq!(
        me,
        json!({ "user": "alice", "role": "editor", "auth": "session", "csrf_token": csrf })
    );
    let made = alice
        .archive()
        .create(&scenario_body("From the page"))
        .await
        .expect(201);
    assert_eq!(
        (made["author"].as_str(), made["owner"].as_str()),
        (Some("alice"), Some("alice"))
    );

    let out = alice.send(Method::POST, "/api/v1/logout", |r| r).await;
    let cleared = out.set_cookie(SESSION_COOKIE);
    assert_eq!(out.status(), 204, "{}", out.text());
    let cleared = cleared.expect("logout clears the cookie");
    assert!(
        cleared.value.is_empty()
            || cleared.has("Max-Age=0")
            || cleared
                .attributes
                .iter()
                .any(|a| a.to_ascii_lowercase().starts_with("expires=")),
        "{cleared:?}"
    );
    assert_unauthenticated(alice.get("/api/v1/me").await);
    assert_unauthenticated(alice.archive().create(&scenario_body("After logout")).await);
    assert_eq!(app.archive().list_all("", 100).await.len(), 1);
}

#[tokio::test]
async fn api2_admins_manage_users_and_a_deleted_user_loses_sessions_and_tokens() {
    let app = TestApp::spawn(&[]).await;
    let made = app
        .post_json(
            "/api/v1/users",
            &json!({ "name": "carol", "role": "viewer", "password": PASSWORD }),
        )
        .await
        .expect(201);
    assert_eq!(
        (
            made["name"].as_str(),
            made["role"].as_str(),
            made["has_password"].as_bool()
        ),
        (Some("carol"), Some("viewer"), Some(true)),
        "{made}"
    );
    assert!(made.get("password").is_none() && !made.to_string().contains(PASSWORD));
    let users = items(app.get("/api/v1/users").await).await;
    let tester = users
        .iter()
        .find(|u| u["name"] == "tester")
        .expect("tester is listed");
    assert_eq!(
        (tester["role"].as_str(), tester["has_password"].as_bool()),
        (Some("admin"), Some(false))
    );
    assert!(
        users
            .iter()
            .all(|u| u.get("password").is_none() && u.get("password_hash").is_none())
    );

    let carol = app.login("carol", PASSWORD).await;
    assert_eq!(carol.me().await["role"], "viewer");
    let promoted = app
        .patch_json("/api/v1/users/carol", &json!({ "role": "editor" }))
        .await
        .expect(200);
    assert_eq!(promoted["role"], "editor");
    assert_eq!(
        carol.me().await["role"],
        "editor",
        "the session sees the new role at once"
    );
    // A new password signs every session out; the old one no longer signs in.
    let changed = app
        .patch_json(
            "/api/v1/users/carol",
            &json!({ "password": "a new passphrase" }),
        )
        .await
        .expect(200);
    assert_eq!(
        (changed["role"].as_str(), changed["has_password"].as_bool()),
        (Some("editor"), Some(true))
    );
    assert_unauthenticated(carol.get("/api/v1/me").await);
    app.anonymous()
        .post_json(
            "/api/v1/login",
            &json!({ "user": "carol", "password": PASSWORD }),
        )
        .await
        .expect_problem(401);
    let carol_again = app.login("carol", "a new passphrase").await;
    assert_eq!(carol_again.me().await["role"], "editor");
    let carol_token = app.user("carol", "editor").await;

    let deleted = app.delete("/api/v1/users/carol").await;
    assert_eq!(deleted.status(), 204, "{}", deleted.text());
    assert_unauthenticated(carol_again.get("/api/v1/me").await);
    assert_unauthenticated(carol_token.get("/api/v1/me").await);
    let users = items(app.get("/api/v1/users").await).await;
    assert!(users.iter().all(|u| u["name"] != "carol"), "{users:?}");
}

#[tokio::test]
async fn api3_owner_author_role_and_visibility_cannot_be_set_through_any_body() {
    let app = TestApp::spawn(&[]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    let alice = app.user("alice", "editor").await;
    let forged = [
        ("author", json!("mallory")),
        ("owner", json!("mallory")),
        ("role", json!("admin")),
        ("visibility", json!("private")),
        ("grants", json!([{ "user": "alice", "level": "manage" }])),
    ];

    let original = alice
        .archive()
        .create(&scenario_body("Honest"))
        .await
        .expect(201);
    let id = id_of(&original);
    for (key, value) in &forged {
        let mut body = scenario_body("Forged");
        body[key] = value.clone();
        let problem = alice.archive().create(&body).await.expect_problem(422);
        assert_eq!(
            error_fields(&problem),
            [*key],
            "POST scenario {key}: {problem}"
        );
        let mut body = scenario_body("Honest");
        body["scenario"] = short_scenario(0.3);
        body[key] = value.clone();
        let problem = alice.archive().put(&id, &body).await.expect_problem(422);
        assert_eq!(
            error_fields(&problem),
            [*key],
            "PUT scenario {key}: {problem}"
        );
        let mut body = json!({ "scenario": short_scenario(0.1) });
        body[key] = value.clone();
        let problem = alice.jobs().submit(&body).await.expect_problem(422);
        assert_eq!(error_fields(&problem), [*key], "POST job {key}: {problem}");
    }
    assert_eq!(
        app.archive().list_all("", 100).await.len(),
        1,
        "no scenario stored"
    );
    let history = app.archive().versions(&id).await.expect(200);
    assert_eq!(
        history["items"].as_array().unwrap().len(),
        1,
        "no version stored"
    );
    let kept = app.archive().get(&id).await.expect(200);
    assert_eq!(
        (
            kept["owner"].as_str(),
            kept["author"].as_str(),
            kept["visibility"].as_str()
        ),
        (Some("alice"), Some("alice"), Some("team"))
    );
    assert!(
        app.jobs().list_all("", 100).await.is_empty(),
        "no job stored"
    );

    // A token is the caller's own: its body cannot name another user or a role.
    let before = items(alice.get("/api/v1/tokens").await).await.len();
    for (key, value) in [("user", json!("tester")), ("role", json!("admin"))] {
        let mut body = json!({ "name": "escalate" });
        body[key] = value;
        let problem = alice
            .post_json("/api/v1/tokens", &body)
            .await
            .expect_problem(422);
        assert_eq!(error_fields(&problem), [key], "POST token {key}: {problem}");
    }
    assert_eq!(items(alice.get("/api/v1/tokens").await).await.len(), before);
    assert_eq!(
        items(app.get("/api/v1/tokens?user=tester").await)
            .await
            .len(),
        1,
        "no token was made for tester"
    );

    // A user update takes only role and password: anything else stores nothing.
    for body in [
        json!({ "role": "admin", "name": "mallory" }),
        json!({ "role": "admin", "has_password": false }),
        json!({ "password": "long enough, surely", "owner": "tester" }),
    ] {
        let problem = app
            .patch_json("/api/v1/users/alice", &body)
            .await
            .expect_problem(422);
        let unknown = error_fields(&problem);
        assert!(
            unknown.len() == 1 && ["name", "has_password", "owner"].contains(&unknown[0].as_str()),
            "PATCH user {body}: {problem}"
        );
    }
    let problem = app
        .post_json(
            "/api/v1/users",
            &json!({ "name": "eve", "role": "viewer", "owner": "x" }),
        )
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["owner"]);
    let users = items(app.get("/api/v1/users").await).await;
    let alice_row = users.iter().find(|u| u["name"] == "alice").unwrap();
    assert_eq!(alice_row["role"], "editor", "the role did not change");
    assert!(
        users
            .iter()
            .all(|u| u["name"] != "eve" && u["name"] != "mallory")
    );
    app.login("alice", PASSWORD).await;
}

#[tokio::test]
async fn api3_an_import_keeps_the_files_authors_as_originals_and_the_importer_as_author() {
    let app = TestApp::spawn(&[]).await;
    let v1 = app
        .archive()
        .create(&scenario_body("Third party"))
        .await
        .expect(201);
    let id = id_of(&v1);
    let mut next = scenario_body("Third party");
    next["scenario"] = short_scenario(0.2);
    app.archive().put(&id, &next).await.expect(201);
    let mut file = app.archive().export(&id).await.expect(200);
    // The file claims other authors (people who are not users here).
    file["versions"][0]["author"] = json!("ana");
    file["versions"][1]["author"] = json!("admin");
    file["scenario"]["author"] = json!("ana");
    let dates: Vec<Value> = (0..2)
        .map(|n| file["versions"][n]["created_at"].clone())
        .collect();

    let bob = app.user("bob", "editor").await;
    let imported = bob
        .archive()
        .import(&file, Some("Imported"))
        .await
        .expect(201);
    let new_id = id_of(&imported);
    assert_eq!(imported["owner"], "bob", "the importer owns it: {imported}");
    assert_eq!(imported["author"], "bob", "{imported}");
    for (n, original) in [(1, "ana"), (2, "admin")] {
        let version = bob.archive().version(&new_id, n).await.expect(200);
        assert_eq!(version["author"], "bob", "version {n}: {version}");
        assert_eq!(
            version["original_author"], original,
            "version {n}: {version}"
        );
        assert_eq!(
            version["original_created_at"],
            dates[n - 1],
            "version {n}: {version}"
        );
    }
    let history = items(bob.archive().versions(&new_id).await).await;
    assert!(history.iter().all(|v| v["author"] == "bob"), "{history:?}");
    // The file's "admin" is a name, not a principal: bob has not become an admin.
    assert_forbidden(bob.get("/api/v1/users").await, "admin");
}

#[tokio::test]
async fn api4_a_principal_over_its_rate_limit_gets_429_with_retry_after() {
    let app = TestApp::spawn(&["--rate-limit-per-s", "1"]).await;
    let bob = app.user("bob", "viewer").await;
    let mut limited = None;
    for n in 0..1000 {
        let answer = app.get("/api/v1/me").await;
        if answer.status() == 429 {
            limited = Some((n, answer));
            break;
        }
        answer.expect(200);
    }
    let (n, answer) = limited.expect("1000 requests at once and never a 429");
    let retry: u64 = answer
        .header("retry-after")
        .parse()
        .expect("Retry-After in seconds");
    assert!(retry >= 1);
    answer.expect_problem(429);
    assert!(n >= 1, "the first request passes");
    assert_eq!(bob.me().await["user"], "bob", "the limit is per principal");
}

#[tokio::test]
async fn api5_viewers_cannot_write_and_editors_cannot_administer() {
    let app = TestApp::spawn(&[]).await;
    let scenario = app
        .archive()
        .create(&scenario_body("Tester's"))
        .await
        .expect(201);
    let id = id_of(&scenario);
    let file = app.archive().export(&id).await.expect(200);
    let job = app.jobs().submit_scenario(short_scenario(0.1)).await;
    app.jobs().wait_finished(&job).await;

    let vic = app.user("vic", "viewer").await;
    // A viewer reads everything that is not private ...
    vic.jobs().get(&job).await.expect(200);
    assert_eq!(vic.jobs().list_all("", 100).await.len(), 1);
    assert_eq!(
        vic.archive().get(&id).await.expect(200)["my_access"],
        "read"
    );
    vic.archive().export(&id).await.expect(200);
    // ... and writes nothing.
    assert_forbidden(
        vic.jobs()
            .submit(&json!({ "scenario": short_scenario(0.1) }))
            .await,
        "editor",
    );
    assert_forbidden(
        vic.jobs().submit(&json!({ "scenario_id": id })).await,
        "editor",
    );
    assert_forbidden(
        vic.archive().create(&scenario_body("Vic's")).await,
        "editor",
    );
    assert_forbidden(
        vic.archive().import(&file, Some("Vic's copy")).await,
        "editor",
    );
    assert_forbidden(vic.archive().put(&id, &scenario_body("Tester's")).await, "");
    assert_forbidden(vic.archive().delete(&id).await, "");
    assert_forbidden(vic.jobs().cancel(&job).await, "");
    assert_forbidden(vic.jobs().delete(&job).await, "");
    assert_eq!(app.jobs().list_all("", 100).await.len(), 1, "no job made");
    assert_eq!(
        app.archive().list_all("", 100).await.len(),
        1,
        "no scenario made"
    );

    // An editor administers nothing.
    let ed = app.user("ed", "editor").await;
    assert_forbidden(ed.get("/api/v1/users").await, "admin");
    assert_forbidden(
        ed.post_json("/api/v1/users", &json!({ "name": "eve", "role": "admin" }))
            .await,
        "admin",
    );
    assert_forbidden(
        ed.patch_json("/api/v1/users/ed", &json!({ "role": "admin" }))
            .await,
        "admin",
    );
    assert_forbidden(ed.delete("/api/v1/users/vic").await, "admin");
    assert_forbidden(ed.get("/api/v1/audit").await, "admin");
    let users = items(app.get("/api/v1/users").await).await;
    let roles: Vec<(String, String)> = users
        .iter()
        .map(|u| {
            (
                u["name"].as_str().unwrap().into(),
                u["role"].as_str().unwrap().into(),
            )
        })
        .collect();
    for (name, role) in [("tester", "admin"), ("vic", "viewer"), ("ed", "editor")] {
        assert!(roles.contains(&(name.into(), role.into())), "{roles:?}");
    }
    assert!(roles.iter().all(|(name, _)| name != "eve"), "{roles:?}");
}

/// Asserts the security headers of one answer, and that it carries no CORS header.
fn assert_security_headers(answer: &Answer) {
    let request = answer.request();
    let csp = answer.header("content-security-policy");
    assert!(
        csp.contains("default-src 'self'") && csp.contains("frame-ancestors 'none'"),
        "{request}: Content-Security-Policy: {csp}"
    );
    assert_eq!(
        answer.header("x-content-type-options"),
        "nosniff",
        "{request}"
    );
    assert_eq!(answer.header("referrer-policy"), "no-referrer", "{request}");
    assert_eq!(answer.header("x-frame-options"), "DENY", "{request}");
    let cors: Vec<&str> = answer
        .headers()
        .keys()
        .map(|name| name.as_str())
        .filter(|name| name.starts_with("access-control-"))
        .collect();
    assert!(cors.is_empty(), "{request}: CORS headers {cors:?}");
}

#[tokio::test]
async fn api8_every_answer_carries_the_security_headers_and_none_allows_cors() {
    let app = TestApp::spawn(&[]).await;
    let evil = |r: reqwest::RequestBuilder| r.header("origin", "http://evil.example");
    let answers = [
        app.get("/api/v1/jobs").await,
        app.send(Method::GET, "/api/v1/jobs", evil).await,
        app.send(Method::GET, "/", evil).await,
        app.get("/").await,
        app.get("/healthz").await,
        app.get("/api/v1/openapi.json").await,
        app.get("/api/v1/no-such-thing").await,
        app.anonymous().get("/api/v1/me").await,
        app.anonymous().send(Method::GET, "/api/v1/me", evil).await,
        app.jobs().submit(&json!({ "scenaro": {} })).await,
        app.anonymous()
            .send(Method::OPTIONS, "/api/v1/jobs", |r| {
                r.header("origin", "http://evil.example")
                    .header("access-control-request-method", "POST")
                    .header("access-control-request-headers", "authorization")
            })
            .await,
        app.anonymous()
            .post_json("/api/v1/login", &json!({ "user": "x", "password": "y" }))
            .await,
    ];
    for answer in &answers {
        assert_security_headers(answer);
    }
    assert_eq!(answers[3].status(), 200, "the page");
    assert!(answers[3].header("content-type").starts_with("text/html"));
}

#[tokio::test]
async fn api8_json_endpoints_refuse_other_content_types_with_415() {
    let app = TestApp::spawn(&[]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    let job = json!({ "scenario": short_scenario(0.1) }).to_string();
    let scenario = scenario_body("Plain").to_string();
    let login = json!({ "user": "alice", "password": PASSWORD }).to_string();
    let cases = [
        (&*app as &Api, "/api/v1/jobs", job.as_str()),
        (&app, "/api/v1/scenarios", scenario.as_str()),
        (&app, "/api/v1/tokens", r#"{"name": "plain"}"#),
        (
            &app,
            "/api/v1/users",
            r#"{"name": "plain", "role": "viewer"}"#,
        ),
        (&app.anonymous(), "/api/v1/login", login.as_str()),
    ];
    for (api, path, body) in cases {
        for content_type in [
            "text/plain",
            "application/x-www-form-urlencoded",
            "multipart/form-data; boundary=x",
        ] {
            let answer = api
                .send(Method::POST, path, |r| {
                    r.header("content-type", content_type)
                        .body(body.to_string())
                })
                .await;
            assert!(answer.set_cookie(SESSION_COOKIE).is_none());
            answer.expect_problem(415);
        }
    }
    assert!(app.jobs().list_all("", 100).await.is_empty());
    assert!(app.archive().list_all("", 100).await.is_empty());
    let tokens = items(app.get("/api/v1/tokens").await).await;
    assert!(tokens.iter().all(|t| t["name"] != "plain"));
    let users = items(app.get("/api/v1/users").await).await;
    assert!(users.iter().all(|u| u["name"] != "plain"));
}

/// The status of `GET /api/v1/me` to the app at `base_url` with `Host: {host}`, sent
/// byte by byte over TCP so that nothing rewrites the Host header.
async fn status_with_host(base_url: &str, host: &str, token: &str) -> (u16, String) {
    let addr = base_url.strip_prefix("http://").expect("an http base URL");
    let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
    let request = format!(
        "GET /api/v1/me HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\n\
         Connection: close\r\n\r\n"
    );
    stream.write_all(request.as_bytes()).await.unwrap();
    let mut answer = Vec::new();
    tokio::time::timeout(Duration::from_secs(60), stream.read_to_end(&mut answer))
        .await
        .expect("an answer within the hang guard")
        .unwrap();
    let answer = String::from_utf8_lossy(&answer).into_owned();
    let status = answer
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP answer: {answer}"));
    (status, answer)
}

#[tokio::test]
async fn api8_a_foreign_host_header_is_refused() {
    let app = TestApp::spawn(&[]).await;
    let token = app.token().unwrap();
    let port = app.base_url().rsplit(':').next().unwrap().to_string();
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        "localhost".to_string(),
        format!("[::1]:{port}"),
    ] {
        let (status, answer) = status_with_host(app.base_url(), &host, token).await;
        assert_eq!(status, 200, "Host: {host}: {answer}");
    }
    for host in [
        "evil.example".to_string(),
        format!("evil.example:{port}"),
        format!("127.0.0.1.evil.example:{port}"),
        format!("localhost.evil.example:{port}"),
    ] {
        let (status, answer) = status_with_host(app.base_url(), &host, token).await;
        assert_eq!(status, 421, "Host: {host} is not ours: {answer}");
        assert!(
            answer.contains("application/problem+json"),
            "a problem: {answer}"
        );
        assert!(!answer.contains("\"user\""), "Host: {host}: {answer}");
    }
}

#[tokio::test]
async fn api8_behind_an_https_public_url_the_cookie_is_secure_and_that_host_is_served() {
    let app = TestApp::spawn(&["--public-url", "https://csdlab.example.com"]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    let answer = app
        .anonymous()
        .post_json(
            "/api/v1/login",
            &json!({ "user": "alice", "password": PASSWORD }),
        )
        .await;
    let cookie = answer.set_cookie(SESSION_COOKIE).expect("a session cookie");
    for attribute in ["Secure", "HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(cookie.has(attribute), "{attribute} in {cookie:?}");
    }
    answer.expect(200);
    let token = app.token().unwrap();
    for host in ["csdlab.example.com", "CSDLAB.example.com:443", "localhost"] {
        let (status, answer) = status_with_host(app.base_url(), host, token).await;
        assert_eq!(status, 200, "Host: {host}: {answer}");
    }
    for host in [
        "other.example.com",
        "example.com",
        "csdlab.example.com.evil.example",
    ] {
        let (status, answer) = status_with_host(app.base_url(), host, token).await;
        assert_eq!(status, 421, "Host: {host}: {answer}");
    }
}

#[tokio::test]
async fn api8_auth_none_is_refused_off_loopback_and_is_the_local_admin_on_it() {
    let db = TestDb::fresh();
    let mut child = std::process::Command::new(csdlab_bin())
        .args(["serve", "--auth", "none", "--listen", "0.0.0.0:0", "--db"])
        .arg(db.arg())
        .arg("--static-dir")
        .arg(workspace_root().join("static"))
        .current_dir(db.dir())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start csdlab serve");
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("csdlab serve --auth none --listen 0.0.0.0:0 kept running");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(!output.status.success(), "it must refuse: {stderr}");
    assert!(!stdout.contains("listening"), "{stdout}");
    assert!(
        stderr.to_lowercase().contains("loopback"),
        "it says why (only on a loopback address): {stderr}"
    );

    let app = TestApp::spawn(&["--auth", "none"]).await;
    let nobody = app.anonymous();
    let me = nobody.me().await;
    assert_eq!(
        (
            me["user"].as_str(),
            me["role"].as_str(),
            me["auth"].as_str()
        ),
        (Some("local"), Some("admin"), Some("none")),
        "{me}"
    );
    let job = nobody
        .jobs()
        .submit(&json!({ "scenario": short_scenario(0.1) }))
        .await
        .expect(202);
    assert_eq!(job["owner"], "local", "{job}");
    let made = nobody
        .archive()
        .create(&scenario_body("Local"))
        .await
        .expect(201);
    assert_eq!(made["author"], "local");
    nobody.get("/api/v1/users").await.expect(200);
    nobody.get("/api/v1/audit").await.expect(200);
}

#[tokio::test]
async fn csrf_a_cookie_write_needs_the_csrf_token_and_the_servers_own_origin() {
    let app = TestApp::spawn(&[]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    let alice = app.login("alice", PASSWORD).await;
    let (cookie, csrf) = alice.session().unwrap();
    let (cookie, csrf) = (cookie.to_string(), csrf.to_string());
    let nobody = app.anonymous();
    let origin = app.origin().to_string();
    let forged: [(&str, Option<&str>, Option<&str>); 6] = [
        ("no CSRF token", None, Some(origin.as_str())),
        (
            "a wrong CSRF token",
            Some("not-the-token"),
            Some(origin.as_str()),
        ),
        (
            "a foreign Origin",
            Some(csrf.as_str()),
            Some("http://evil.example"),
        ),
        (
            "a look-alike Origin",
            Some(csrf.as_str()),
            Some("http://127.0.0.1.evil.example"),
        ),
        ("a null Origin", Some(csrf.as_str()), Some("null")),
        ("no Origin", Some(csrf.as_str()), None),
    ];
    for (what, token, from) in forged {
        let shape = |r: reqwest::RequestBuilder| {
            let mut r = with_cookie(&cookie)(r);
            if let Some(token) = token {
                r = r.header("x-csrf-token", token);
            }
            if let Some(from) = from {
                r = r.header("origin", from);
            }
            r
        };
        let answer = nobody
            .send(Method::POST, "/api/v1/scenarios", |r| {
                shape(r).json(&scenario_body("Forged"))
            })
            .await;
        assert_eq!(answer.status(), 403, "{what}: {}", answer.text());
        answer.expect_problem(403);
        nobody
            .send(Method::POST, "/api/v1/jobs", |r| {
                shape(r).json(&json!({ "scenario": short_scenario(0.1) }))
            })
            .await
            .expect_problem(403);
        nobody
            .send(Method::POST, "/api/v1/tokens", |r| {
                shape(r).json(&json!({ "name": "stolen" }))
            })
            .await
            .expect_problem(403);
        let logout = nobody.send(Method::POST, "/api/v1/logout", shape).await;
        assert_eq!(logout.status(), 403, "{what}: logout {}", logout.text());
    }
    assert!(
        app.archive().list_all("", 100).await.is_empty(),
        "nothing created"
    );
    assert!(
        app.jobs().list_all("", 100).await.is_empty(),
        "nothing queued"
    );
    let tokens = items(app.get("/api/v1/tokens?user=alice").await).await;
    assert!(tokens.is_empty(), "{tokens:?}");
    assert_eq!(alice.me().await["user"], "alice", "the session survived");

    // Signing in from another site's page would sign the browser in as someone else.
    let credentials = json!({ "user": "alice", "password": PASSWORD });
    for from in ["http://evil.example", "null"] {
        let answer = nobody
            .send(Method::POST, "/api/v1/login", |r| {
                r.header("origin", from).json(&credentials)
            })
            .await;
        assert!(answer.set_cookie(SESSION_COOKIE).is_none(), "Origin {from}");
        answer.expect_problem(403);
    }

    // The same request with both is what the page sends: it works.
    let made = nobody
        .send(Method::POST, "/api/v1/scenarios", |r| {
            with_cookie(&cookie)(r)
                .header("x-csrf-token", csrf.as_str())
                .header("origin", origin.as_str())
                .json(&scenario_body("Genuine"))
        })
        .await
        .expect(201);
    assert_eq!(made["author"], "alice");
    assert_eq!(app.archive().list_all("", 100).await.len(), 1);
}

#[tokio::test]
async fn idempotency_keys_are_scoped_per_principal_and_bound_to_their_body() {
    let app = TestApp::spawn(&[]).await;
    let bob = app.user("bob", "editor").await;
    let body = json!({ "scenario": short_scenario(0.1), "label": "once" });
    let key = "shared-key-1";
    let tester_job = app
        .jobs()
        .submit_with_idempotency_key(&body, key)
        .await
        .expect(202);
    let bob_job = bob
        .jobs()
        .submit_with_idempotency_key(&body, key)
        .await
        .expect(202);
    assert_ne!(
        tester_job["id"], bob_job["id"],
        "one key, two principals, two jobs"
    );
    assert_eq!(tester_job["owner"], "tester");
    assert_eq!(bob_job["owner"], "bob", "bob did not get tester's job");
    let retry = app
        .jobs()
        .submit_with_idempotency_key(&body, key)
        .await
        .expect(202);
    assert_eq!(retry["id"], tester_job["id"], "a retry is the same job");

    let other = json!({ "scenario": short_scenario(0.2), "label": "once" });
    let problem = app
        .jobs()
        .submit_with_idempotency_key(&other, key)
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["Idempotency-Key"], "{problem}");
    assert_eq!(app.jobs().list_all("", 100).await.len(), 2);
}

/// The one audit entry of `action` on `object` (an id or name the entry's object names).
fn audit_entry<'a>(log: &'a [Value], action: &str, object: &str) -> &'a Value {
    let found: Vec<&Value> = log
        .iter()
        .filter(|e| {
            e["action"] == action && e["object"].as_str().is_some_and(|o| o.contains(object))
        })
        .collect();
    assert!(
        !found.is_empty(),
        "no {action} of {object} in the audit log:\n{}",
        serde_json::to_string_pretty(log).unwrap()
    );
    found[0]
}

#[tokio::test]
async fn audit_records_every_state_change_with_actor_and_object_and_cannot_be_altered() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    app.add_user("alice", "editor", Some(PASSWORD)).await;
    app.anonymous()
        .post_json(
            "/api/v1/login",
            &json!({ "user": "alice", "password": "guess" }),
        )
        .await
        .expect_problem(401);
    let alice = app.login("alice", PASSWORD).await;

    let token = alice
        .post_json("/api/v1/tokens", &json!({ "name": "ci" }))
        .await
        .expect(201);
    let token_id = id_of(&token);
    assert_eq!(
        alice
            .delete(&format!("/api/v1/tokens/{token_id}"))
            .await
            .status(),
        204
    );
    let user = app
        .post_json(
            "/api/v1/users",
            &json!({ "name": "carol", "role": "viewer" }),
        )
        .await
        .expect(201);
    assert_eq!(user["has_password"], false);
    app.patch_json("/api/v1/users/carol", &json!({ "role": "editor" }))
        .await
        .expect(200);

    let scenario = alice
        .archive()
        .create(&scenario_body("Audited"))
        .await
        .expect(201);
    let scenario_id = id_of(&scenario);
    let mut next = scenario_body("Audited");
    next["scenario"] = short_scenario(0.2);
    alice.archive().put(&scenario_id, &next).await.expect(201);
    alice
        .archive()
        .set_access(
            &scenario_id,
            &json!({ "visibility": "team", "grants": [{ "user": "carol", "level": "read" }] }),
        )
        .await
        .expect(200);
    let file = alice.archive().export(&scenario_id).await.expect(200);
    let copy = alice
        .archive()
        .import(&file, Some("Audited copy"))
        .await
        .expect(201);
    let copy_id = id_of(&copy);
    assert_eq!(alice.archive().delete(&copy_id).await.status(), 204);

    let job = alice.jobs().submit_scenario(long_scenario()).await;
    alice.jobs().cancel(&job).await.expect(200);
    assert_eq!(alice.jobs().delete(&job).await.status(), 204);
    assert_eq!(app.delete("/api/v1/users/carol").await.status(), 204);
    assert_eq!(
        alice
            .send(Method::POST, "/api/v1/logout", |r| r)
            .await
            .status(),
        204
    );

    let log = {
        let mut log = Vec::new();
        let mut cursor = None::<String>;
        for _ in 0..20 {
            let path = match &cursor {
                Some(c) => format!("/api/v1/audit?limit=5&cursor={c}"),
                None => "/api/v1/audit?limit=5".to_string(),
            };
            let page = app.get(&path).await.expect(200);
            let items = page["items"].as_array().unwrap();
            assert!(items.len() <= 5, "{page}");
            log.extend(items.iter().cloned());
            match page["next_cursor"].as_str() {
                Some(next) => cursor = Some(next.to_string()),
                None => break,
            }
        }
        log
    };
    let seqs: Vec<i64> = log.iter().map(|e| e["seq"].as_i64().unwrap()).collect();
    assert!(
        seqs.windows(2).all(|w| w[0] > w[1]),
        "newest first: {seqs:?}"
    );
    for entry in &log {
        for key in [
            "seq", "at", "actor", "action", "object", "address", "detail",
        ] {
            assert!(entry.get(key).is_some(), "{key} in {entry}");
        }
    }

    let expected = [
        ("token.create", "alice", token_id.as_str()),
        ("token.revoke", "alice", token_id.as_str()),
        ("user.create", "tester", "carol"),
        ("user.update", "tester", "carol"),
        ("user.delete", "tester", "carol"),
        ("scenario.create", "alice", scenario_id.as_str()),
        ("scenario.update", "alice", scenario_id.as_str()),
        ("scenario.access", "alice", scenario_id.as_str()),
        ("scenario.import", "alice", copy_id.as_str()),
        ("scenario.delete", "alice", copy_id.as_str()),
        ("job.submit", "alice", job.as_str()),
        ("job.cancel", "alice", job.as_str()),
        ("job.delete", "alice", job.as_str()),
    ];
    for (action, actor, object) in expected {
        let entry = audit_entry(&log, action, object);
        assert_eq!(entry["actor"], actor, "{entry}");
    }
    for action in ["login", "login.failed", "logout"] {
        let entry = log
            .iter()
            .find(|e| e["action"] == action)
            .unwrap_or_else(|| panic!("no {action} in {log:?}"));
        assert!(entry.to_string().contains("alice"), "{entry}");
        assert!(
            entry["address"]
                .as_str()
                .is_some_and(|a| a.contains("127.0.0.1")),
            "the address of a {action}: {entry}"
        );
    }
    let position = |action: &str| log.iter().position(|e| e["action"] == action).unwrap();
    assert!(
        position("logout") < position("scenario.create")
            && position("scenario.create") < position("login"),
        "newest first"
    );

    // The table refuses UPDATE and DELETE, whoever asks.
    let mut db = app.db.connect().await;
    let columns: Vec<(String,)> = db
        .fetch_all(
            db.pick(
                "SELECT name FROM pragma_table_info('audit')",
                "SELECT column_name::text FROM information_schema.columns \
                 WHERE table_name = 'audit' ORDER BY ordinal_position",
            ),
            &[],
        )
        .await
        .unwrap();
    assert!(!columns.is_empty(), "a table named audit");
    let count = "SELECT count(*) FROM audit";
    let (before,): (i64,) = db.fetch_one(count, &[]).await.unwrap();
    assert!(before >= log.len() as i64);
    let (column,) = &columns[columns.len() - 1];
    for statement in [
        format!("UPDATE audit SET {column} = {column}"),
        "DELETE FROM audit".to_string(),
    ] {
        let error = db
            .execute(sqlx::AssertSqlSafe(statement.clone()), &[])
            .await
            .expect_err(&format!("{statement} must fail"));
        assert!(
            !error.to_string().contains("no such") && !error.to_string().contains("does not exist"),
            "{statement}: {error}"
        );
    }
    assert_eq!(db.fetch_one::<(i64,)>(count, &[]).await.unwrap().0, before);
}

#[tokio::test]
async fn first_start_prints_a_one_time_admin_login_link() {
    let server = TestServer::start_empty(&[]).await;
    let line = server
        .next_stdout_line(Duration::from_secs(60))
        .await
        .expect("a second stdout line");
    let link = line
        .strip_prefix("csdlab: sign in as admin at ")
        .unwrap_or_else(|| panic!("the second line: {line:?}"))
        .trim()
        .to_string();
    let prefix = format!("{}/login?once=", server.base_url());
    assert!(
        link.starts_with(&prefix) && link.len() > prefix.len() + 16,
        "{link}"
    );

    let nobody = server.anonymous();
    assert_unauthenticated(nobody.get("/api/v1/me").await);
    let answer = nobody.get(&link).await;
    assert_eq!(answer.status(), 303, "{}", answer.text());
    assert_eq!(answer.header("location"), "/");
    let cookie = answer
        .set_cookie(SESSION_COOKIE)
        .expect("the link sets the cookie");
    assert!(
        cookie.has("HttpOnly") && cookie.has("SameSite=Strict"),
        "{cookie:?}"
    );
    let me = nobody
        .send(Method::GET, "/api/v1/me", with_cookie(&cookie.value))
        .await
        .expect(200);
    assert_eq!(
        (
            me["user"].as_str(),
            me["role"].as_str(),
            me["auth"].as_str()
        ),
        (Some("admin"), Some("admin"), Some("session")),
        "{me}"
    );
    let admin = nobody.with_session(&cookie.value, me["csrf_token"].as_str().unwrap());
    admin.get("/api/v1/users").await.expect(200);

    // Used once, the link is spent; a made-up one never worked.
    let again = nobody.get(&link).await;
    assert!(again.set_cookie(SESSION_COOKIE).is_none());
    again.expect_problem(401);
    nobody
        .get("/login?once=AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA")
        .await
        .expect_problem(401);

    let listed = crate::harness::csdlab(
        [
            "users".as_ref(),
            "list".as_ref(),
            "--db".as_ref(),
            server.db.arg().as_os_str(),
        ],
        server.db.dir(),
    );
    assert!(listed.status.success());
    let listed = String::from_utf8_lossy(&listed.stdout);
    let users: Vec<Vec<&str>> = listed
        .lines()
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(users, [["admin", "admin"]], "{listed}");
}

#[tokio::test]
async fn a_second_start_prints_no_login_link_and_the_cli_makes_principals_while_it_runs() {
    let mut server = TestServer::start(&[]).await;
    // The link would follow the listening line at once: by the time a request has been
    // answered it would be there.
    assert_eq!(server.me().await["user"], "tester");
    assert_eq!(
        server.next_stdout_line(Duration::from_millis(500)).await,
        None,
        "a database with users needs no link"
    );

    // Users, tokens and login links made on the command line while the server runs
    // work at once.
    let viewer = server.user("vic", "viewer").await;
    assert_eq!(viewer.me().await["role"], "viewer");
    server.add_user("alice", "editor", Some(PASSWORD)).await;
    assert_eq!(
        server.login("alice", PASSWORD).await.me().await["user"],
        "alice"
    );
    let link = server.login_link("tester");
    assert!(
        link.starts_with(&format!("{}/login?once=", server.base_url())),
        "{link}"
    );
    let answer = server.anonymous().get(&link).await;
    assert_eq!(answer.status(), 303, "{}", answer.text());
    let cookie = answer.set_cookie(SESSION_COOKIE).expect("a session cookie");
    let me = server
        .anonymous()
        .send(Method::GET, "/api/v1/me", with_cookie(&cookie.value))
        .await
        .expect(200);
    assert_eq!(
        (me["user"].as_str(), me["auth"].as_str()),
        (Some("tester"), Some("session"))
    );
    server.anonymous().get(&link).await.expect_problem(401);

    server.restart().await;
    assert_eq!(
        server.me().await["user"],
        "tester",
        "the token survives a restart"
    );
    assert_eq!(
        viewer.at(server.base_url().to_string()).me().await["user"],
        "vic"
    );
}

#[tokio::test]
async fn api9_the_openapi_document_describes_the_access_endpoints() {
    let app = TestApp::spawn(&[]).await;
    // The document needs a principal, like the rest of /api/v1.
    assert_unauthenticated(app.anonymous().get("/api/v1/openapi.json").await);
    let doc = app.get("/api/v1/openapi.json").await.expect(200);
    for path in [
        "/api/v1/login",
        "/api/v1/logout",
        "/api/v1/me",
        "/api/v1/tokens",
        "/api/v1/tokens/{id}",
        "/api/v1/users",
        "/api/v1/users/{name}",
        "/api/v1/audit",
        "/api/v1/scenarios/{id}/access",
    ] {
        assert!(doc["paths"][path].is_object(), "{path} is not documented");
    }
}

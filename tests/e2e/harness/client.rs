//! The typed HTTP client of the API: one method per endpoint, grouped by resource
//! (`api.jobs()`, `api.archive()`), plus plain `get`/`post_json`/`post_raw` for the
//! operations routes and [`Api::send`] for requests that are odd on purpose.
//!
//! An [`Api`] acts as one principal: a bearer token, a browser-like session (its cookie,
//! plus `X-CSRF-Token` and `Origin` on every unsafe method) or nobody at all.

use std::fmt::Display;
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use reqwest::header::HeaderMap;
use serde_json::{Value, json};

/// A hang guard for one request, not a speed requirement.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(120);
/// A hang guard for waiting on a job, not a speed requirement.
const JOB_TIMEOUT: Duration = Duration::from_secs(240);
/// How long a study may take before a test calls it hung.
const STUDY_TIMEOUT: Duration = Duration::from_secs(300);
/// A hang guard for paging through a listing.
const MAX_PAGES: usize = 50;

/// The name of the session cookie.
pub const SESSION_COOKIE: &str = "csdlab_session";

/// Who an [`Api`] is.
#[derive(Clone, Debug)]
enum Credentials {
    /// Nothing: an anonymous caller.
    None,
    /// `Authorization: Bearer {token}`.
    Bearer(String),
    /// The session cookie, and the CSRF token that unsafe methods send back.
    Session { cookie: String, csrf: String },
}

/// The API of one running server at `base_url`, as one principal.
#[derive(Clone)]
pub struct Api {
    base_url: String,
    http: reqwest::Client,
    credentials: Credentials,
}

impl Api {
    /// An anonymous client of the server at `base_url`. It never follows redirects, so
    /// that a test sees a 303 as it is.
    pub fn new(base_url: String) -> Api {
        let http = reqwest::Client::builder()
            .timeout(REQUEST_TIMEOUT)
            .redirect(reqwest::redirect::Policy::none())
            .build()
            .expect("build an HTTP client");
        Api {
            base_url,
            http,
            credentials: Credentials::None,
        }
    }

    /// The same principal at another address (after a restart).
    pub fn at(&self, base_url: String) -> Api {
        Api {
            base_url,
            ..self.clone()
        }
    }

    /// A client of the same server with no credentials at all.
    pub fn anonymous(&self) -> Api {
        Api {
            credentials: Credentials::None,
            ..self.clone()
        }
    }

    /// A client of the same server that sends `Authorization: Bearer {token}`.
    pub fn with_token(&self, token: &str) -> Api {
        Api {
            credentials: Credentials::Bearer(token.to_string()),
            ..self.clone()
        }
    }

    /// A client of the same server that acts as a browser with session cookie `cookie`:
    /// it sends the cookie on every request, and `X-CSRF-Token: {csrf}` and its own
    /// `Origin` on every unsafe one.
    pub fn with_session(&self, cookie: &str, csrf: &str) -> Api {
        Api {
            credentials: Credentials::Session {
                cookie: cookie.to_string(),
                csrf: csrf.to_string(),
            },
            ..self.clone()
        }
    }

    /// The bearer token this client sends, if any.
    pub fn token(&self) -> Option<&str> {
        match &self.credentials {
            Credentials::Bearer(token) => Some(token),
            _ => None,
        }
    }

    /// The session cookie's value and the CSRF token, if this client is a session.
    pub fn session(&self) -> Option<(&str, &str)> {
        match &self.credentials {
            Credentials::Session { cookie, csrf } => Some((cookie, csrf)),
            _ => None,
        }
    }

    /// `POST /api/v1/login` as `user` with `password`, which must succeed; the session
    /// it opens, as a client. Asserts the cookie's attributes.
    pub async fn login(&self, user: &str, password: &str) -> Api {
        let answer = self
            .anonymous()
            .post_json(
                "/api/v1/login",
                &json!({ "user": user, "password": password }),
            )
            .await;
        let cookie = answer
            .set_cookie(SESSION_COOKIE)
            .unwrap_or_else(|| panic!("a login sets the {SESSION_COOKIE} cookie"));
        let body = answer.expect(200);
        assert_eq!(body["user"], user, "{body}");
        assert_eq!(body["auth"], "session", "{body}");
        let csrf = body["csrf_token"]
            .as_str()
            .unwrap_or_else(|| panic!("a login answers a csrf_token: {body}"));
        self.with_session(&cookie.value, csrf)
    }

    /// This client's own origin, `http://IP:PORT`: what a browser on its page sends as
    /// `Origin`.
    pub fn origin(&self) -> &str {
        &self.base_url
    }

    /// `GET /api/v1/me`, which must answer 200.
    pub async fn me(&self) -> Value {
        self.get("/api/v1/me").await.expect(200)
    }

    /// `http://IP:PORT`.
    pub fn base_url(&self) -> &str {
        &self.base_url
    }

    /// The absolute URL of `path` (which starts with `/`, or is already absolute).
    pub fn url(&self, path: &str) -> String {
        if path.starts_with("http://") || path.starts_with("https://") {
            path.to_string()
        } else {
            format!("{}{}", self.base_url, path)
        }
    }

    /// Opens GET `path`, which must answer 200 with an event stream.
    pub async fn event_stream(&self, path: &str) -> EventStream {
        let response = self
            .request(reqwest::Method::GET, path)
            .send()
            .await
            .unwrap_or_else(|error| panic!("GET {path}: {error}"));
        assert_eq!(response.status(), 200, "GET {path}");
        let content_type = response.headers()["content-type"].to_str().unwrap();
        assert!(
            content_type.starts_with("text/event-stream"),
            "GET {path}: {content_type}"
        );
        EventStream {
            body: Box::pin(
                response
                    .bytes_stream()
                    .map(|piece| piece.map(|b| b.to_vec())),
            ),
            text: String::new(),
        }
    }

    pub fn jobs(&self) -> Jobs<'_> {
        Jobs { api: self }
    }

    pub fn archive(&self) -> Archive<'_> {
        Archive { api: self }
    }

    pub fn studies(&self) -> Studies<'_> {
        Studies { api: self }
    }

    /// GET `path`, whatever it answers.
    pub async fn get(&self, path: &str) -> Answer {
        self.send(reqwest::Method::GET, path, |r| r).await
    }

    /// POST `body` as JSON to `path`, whatever it answers.
    pub async fn post_json(&self, path: &str, body: &Value) -> Answer {
        self.send(reqwest::Method::POST, path, |r| r.json(body))
            .await
    }

    /// PUT `body` as JSON to `path`, whatever it answers.
    pub async fn put_json(&self, path: &str, body: &Value) -> Answer {
        self.send(reqwest::Method::PUT, path, |r| r.json(body))
            .await
    }

    /// PATCH `body` as JSON to `path`, whatever it answers.
    pub async fn patch_json(&self, path: &str, body: &Value) -> Answer {
        self.send(reqwest::Method::PATCH, path, |r| r.json(body))
            .await
    }

    /// DELETE `path`, whatever it answers.
    pub async fn delete(&self, path: &str) -> Answer {
        self.send(reqwest::Method::DELETE, path, |r| r).await
    }

    /// POST `body` as it is, labelled JSON, to `path` (for malformed bodies).
    pub async fn post_raw(&self, path: &str, body: impl Into<reqwest::Body>) -> Answer {
        self.send(reqwest::Method::POST, path, |r| {
            r.header("content-type", "application/json").body(body)
        })
        .await
    }

    /// `METHOD path` with this client's credentials, shaped further by `build` (odd
    /// headers, bodies, cookies), whatever it answers. On an anonymous client (see
    /// [`Api::anonymous`]) `build` alone decides what the request carries.
    pub async fn send(
        &self,
        method: reqwest::Method,
        path: &str,
        build: impl FnOnce(reqwest::RequestBuilder) -> reqwest::RequestBuilder,
    ) -> Answer {
        let request = format!("{method} {path}");
        let response = build(self.request(method, path))
            .send()
            .await
            .unwrap_or_else(|error| panic!("{request}: {error}"));
        Answer::read(request, response).await
    }

    /// [`Api::send`] that hands back a failed exchange (a refused connection, a server
    /// killed mid-request) instead of panicking: for tests that kill the server or
    /// count what a flood gets.
    pub async fn try_send(
        &self,
        method: reqwest::Method,
        path: &str,
        build: impl FnOnce(reqwest::RequestBuilder) -> reqwest::RequestBuilder,
    ) -> Result<Answer, reqwest::Error> {
        let request = format!("{method} {path}");
        let response = build(self.request(method, path)).send().await?;
        let status = response.status().as_u16();
        let headers = response.headers().clone();
        let body = response.bytes().await?.to_vec();
        Ok(Answer {
            request,
            status,
            headers,
            body,
        })
    }

    /// A request with this client's credentials, not yet sent.
    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let unsafe_method = !matches!(
            method,
            reqwest::Method::GET | reqwest::Method::HEAD | reqwest::Method::OPTIONS
        );
        let builder = self.http.request(method, self.url(path));
        match &self.credentials {
            Credentials::None => builder,
            Credentials::Bearer(token) => builder.bearer_auth(token),
            Credentials::Session { cookie, csrf } => {
                let builder = builder.header("cookie", format!("{SESSION_COOKIE}={cookie}"));
                if unsafe_method {
                    builder
                        .header("x-csrf-token", csrf)
                        .header("origin", self.origin())
                } else {
                    builder
                }
            }
        }
    }

    /// Every item of a cursor-paged listing `path?limit={limit}&{query}`, in order;
    /// asserts that no page holds more than `limit` items.
    async fn list_all(&self, path: &str, query: &str, limit: usize) -> Vec<Value> {
        let mut items = Vec::new();
        let mut cursor: Option<String> = None;
        for _ in 0..MAX_PAGES {
            let mut page_path = format!("{path}?limit={limit}&{query}");
            if let Some(cursor) = &cursor {
                page_path.push_str(&format!("&cursor={cursor}"));
            }
            let page = self.get(&page_path).await.expect(200);
            let page_items = page["items"].as_array().expect("a page has items");
            assert!(
                page_items.len() <= limit,
                "a page holds at most `limit` items: {page}"
            );
            items.extend(page_items.iter().cloned());
            match page["next_cursor"].as_str() {
                Some(next) => cursor = Some(next.to_string()),
                None => return items,
            }
        }
        panic!("the pagination of {path}?{query} does not end");
    }
}

/// `path?query`, or `path` for an empty query.
fn with_query(path: &str, query: &str) -> String {
    if query.is_empty() {
        path.to_string()
    } else {
        format!("{path}?{query}")
    }
}

/// A whole answer, read: its status, headers and body.
pub struct Answer {
    /// `METHOD /path`, for failure messages.
    request: String,
    status: u16,
    headers: HeaderMap,
    body: Vec<u8>,
}

impl Answer {
    async fn read(request: String, response: reqwest::Response) -> Answer {
        let status = response.status().as_u16();
        let headers = response.headers().clone();
        let body = response
            .bytes()
            .await
            .unwrap_or_else(|error| panic!("{request}: reading the body: {error}"))
            .to_vec();
        Answer {
            request,
            status,
            headers,
            body,
        }
    }

    pub fn status(&self) -> u16 {
        self.status
    }

    /// The value of header `name`; panics if it is absent or not text.
    pub fn header(&self, name: &str) -> &str {
        self.headers
            .get(name)
            .unwrap_or_else(|| panic!("{}: no {name} header", self.request))
            .to_str()
            .expect("a text header")
    }

    /// The value of header `name`, if it is there (and text).
    pub fn header_opt(&self, name: &str) -> Option<&str> {
        self.headers.get(name).and_then(|v| v.to_str().ok())
    }

    /// Every header of the answer.
    pub fn headers(&self) -> &HeaderMap {
        &self.headers
    }

    /// `METHOD /path`, for failure messages.
    pub fn request(&self) -> &str {
        &self.request
    }

    /// The `Set-Cookie` of cookie `name`, if the answer sets it.
    pub fn set_cookie(&self, name: &str) -> Option<SetCookie> {
        self.headers
            .get_all("set-cookie")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .find_map(|line| SetCookie::parse(line).filter(|c| c.name == name))
    }

    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    /// Asserts the status (showing the body if it differs) and parses the body as JSON.
    pub fn expect(self, status: u16) -> Value {
        assert_eq!(
            self.status,
            status,
            "{} answered {}: {}",
            self.request,
            self.status,
            self.text()
        );
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|error| panic!("{}: not JSON ({error}): {}", self.request, self.text()))
    }

    /// Asserts a problem+json answer with `status` and every problem field; returns it.
    pub fn expect_problem(self, status: u16) -> Value {
        let content_type = self.headers.get("content-type").cloned();
        let request = self.request.clone();
        let problem = self.expect(status);
        assert_eq!(
            content_type.as_ref().and_then(|v| v.to_str().ok()),
            Some("application/problem+json"),
            "{request}: {problem}"
        );
        assert_eq!(problem["status"], status, "{request}: {problem}");
        assert!(
            problem["title"].is_string()
                && problem["type"].is_string()
                && problem["detail"].is_string(),
            "{request}: {problem}"
        );
        problem
    }
}

/// One `Set-Cookie` header, split.
#[derive(Debug)]
pub struct SetCookie {
    pub name: String,
    pub value: String,
    /// The attributes as written, e.g. `HttpOnly`, `SameSite=Strict`, `Path=/`.
    pub attributes: Vec<String>,
}

impl SetCookie {
    fn parse(line: &str) -> Option<SetCookie> {
        let mut parts = line.split(';').map(str::trim);
        let (name, value) = parts.next()?.split_once('=')?;
        Some(SetCookie {
            name: name.to_string(),
            value: value.to_string(),
            attributes: parts.map(str::to_string).collect(),
        })
    }

    /// Whether attribute `name` (`HttpOnly`) or `name=value` (`SameSite=Strict`) is
    /// set, ignoring case.
    pub fn has(&self, attribute: &str) -> bool {
        self.attributes
            .iter()
            .any(|a| a.replace(' ', "").eq_ignore_ascii_case(attribute))
    }
}

/// `/api/v1/jobs`.
pub struct Jobs<'a> {
    api: &'a Api,
}

/// `/api/v1/studies`, polled as a test waits for it.
pub struct Studies<'a> {
    api: &'a Api,
}

impl Studies<'_> {
    /// Polls study `id` until `done` holds for it; panics after the hang guard.
    pub async fn wait_until(&self, id: &str, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + STUDY_TIMEOUT;
        loop {
            let study = self
                .api
                .get(&format!("/api/v1/studies/{id}"))
                .await
                .expect(200);
            if done(&study) {
                return study;
            }
            assert!(
                Instant::now() < deadline,
                "study {id} never became {what}: {study}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Waits until study `id` has finished or been cancelled.
    pub async fn wait_finished(&self, id: &str) -> Value {
        self.wait_until(id, "finished", |s| s["status"] != "running")
            .await
    }

    /// Waits until at least `members` of study `id` have succeeded.
    pub async fn wait_succeeded(&self, id: &str, members: u64) -> Value {
        self.wait_until(id, &format!("{members} members done"), |s| {
            s["counts"]["succeeded"].as_u64().unwrap_or(0) >= members
        })
        .await
    }
}

impl Jobs<'_> {
    /// POST /api/v1/jobs.
    pub async fn submit(&self, body: &Value) -> Answer {
        self.api.post_json("/api/v1/jobs", body).await
    }

    /// POST /api/v1/jobs with an `Idempotency-Key`.
    pub async fn submit_with_idempotency_key(&self, body: &Value, key: &str) -> Answer {
        self.api
            .send(reqwest::Method::POST, "/api/v1/jobs", |r| {
                r.header("Idempotency-Key", key).json(body)
            })
            .await
    }

    /// Submits a job that runs `scenario` (no label, the default analysis); returns its id.
    pub async fn submit_scenario(&self, scenario: Value) -> String {
        let job = self
            .submit(&json!({ "scenario": scenario }))
            .await
            .expect(202);
        crate::fixtures::id_of(&job)
    }

    /// GET /api/v1/jobs/{id}.
    pub async fn get(&self, id: &str) -> Answer {
        self.api.get(&format!("/api/v1/jobs/{id}")).await
    }

    /// GET /api/v1/jobs?{query}.
    pub async fn list(&self, query: &str) -> Answer {
        self.api.get(&with_query("/api/v1/jobs", query)).await
    }

    /// Every job of `GET /api/v1/jobs?{query}`, newest first, `limit` to a page.
    pub async fn list_all(&self, query: &str, limit: usize) -> Vec<Value> {
        self.api.list_all("/api/v1/jobs", query, limit).await
    }

    /// POST /api/v1/jobs/{id}/cancel.
    pub async fn cancel(&self, id: &str) -> Answer {
        self.api
            .send(
                reqwest::Method::POST,
                &format!("/api/v1/jobs/{id}/cancel"),
                |r| r,
            )
            .await
    }

    /// DELETE /api/v1/jobs/{id}.
    pub async fn delete(&self, id: &str) -> Answer {
        self.api
            .send(
                reqwest::Method::DELETE,
                &format!("/api/v1/jobs/{id}"),
                |r| r,
            )
            .await
    }

    /// GET /api/v1/jobs/{id}/trace?{query}.
    pub async fn trace(&self, id: &str, query: &str) -> Answer {
        self.api
            .get(&with_query(&format!("/api/v1/jobs/{id}/trace"), query))
            .await
    }

    /// GET /api/v1/jobs/{id}/trace.csv?{query}.
    pub async fn trace_csv(&self, id: &str, query: &str) -> Answer {
        self.api
            .get(&with_query(&format!("/api/v1/jobs/{id}/trace.csv"), query))
            .await
    }

    /// GET /api/v1/jobs/{id}/characteristic.
    pub async fn characteristic(&self, id: &str) -> Answer {
        self.api
            .get(&format!("/api/v1/jobs/{id}/characteristic"))
            .await
    }

    /// Opens GET /api/v1/jobs/{id}/events, which must answer 200 with an event stream.
    pub async fn events(&self, id: &str) -> EventStream {
        self.api
            .event_stream(&format!("/api/v1/jobs/{id}/events"))
            .await
    }

    /// Polls job `id` until `done` holds for it; panics after a generous hang guard.
    pub async fn wait_until(&self, id: &str, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + JOB_TIMEOUT;
        loop {
            let job = self.get(id).await.expect(200);
            if done(&job) {
                return job;
            }
            assert!(
                Instant::now() < deadline,
                "job {id} never became {what}: {job}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Waits until job `id` has succeeded, failed or been cancelled.
    pub async fn wait_finished(&self, id: &str) -> Value {
        self.wait_until(id, "finished", |job| {
            matches!(
                job["status"].as_str(),
                Some("succeeded" | "failed" | "cancelled")
            )
        })
        .await
    }
}

type Body = std::pin::Pin<Box<dyn futures_util::Stream<Item = reqwest::Result<Vec<u8>>> + Send>>;

/// A job's SSE stream, read event by event as they arrive.
pub struct EventStream {
    body: Body,
    text: String,
}

impl EventStream {
    /// The next (event, data) pair, or `None` once the stream has ended.
    pub async fn next(&mut self) -> Option<(String, Value)> {
        loop {
            while let Some(end) = self.text.find("\n\n") {
                let block: String = self.text.drain(..end + 2).collect();
                let mut event = None;
                let mut data = None;
                for line in block.lines() {
                    if let Some(name) = line.strip_prefix("event: ") {
                        event = Some(name.to_string());
                    } else if let Some(json) = line.strip_prefix("data: ") {
                        data = Some(serde_json::from_str(json).unwrap());
                    }
                }
                if let (Some(event), Some(data)) = (event, data) {
                    return Some((event, data));
                }
            }
            let piece = self.body.next().await?.unwrap();
            self.text.push_str(&String::from_utf8_lossy(&piece));
        }
    }

    /// Reads the stream to its end into (event, data) pairs.
    pub async fn collect(mut self) -> Vec<(String, Value)> {
        let mut events = Vec::new();
        while let Some(event) = self.next().await {
            events.push(event);
        }
        events
    }
}

/// `/api/v1/scenarios`, the scenario archive.
pub struct Archive<'a> {
    api: &'a Api,
}

impl Archive<'_> {
    /// POST /api/v1/scenarios.
    pub async fn create(&self, body: &Value) -> Answer {
        self.api.post_json("/api/v1/scenarios", body).await
    }

    /// PUT /api/v1/scenarios/{id}: a new version.
    pub async fn put(&self, id: &str, body: &Value) -> Answer {
        self.api
            .send(
                reqwest::Method::PUT,
                &format!("/api/v1/scenarios/{id}"),
                |r| r.json(body),
            )
            .await
    }

    /// GET /api/v1/scenarios/{id}: the latest version.
    pub async fn get(&self, id: &str) -> Answer {
        self.api.get(&format!("/api/v1/scenarios/{id}")).await
    }

    /// GET /api/v1/scenarios/{id}/versions/{version}.
    pub async fn version(&self, id: &str, version: impl Display) -> Answer {
        self.api
            .get(&format!("/api/v1/scenarios/{id}/versions/{version}"))
            .await
    }

    /// GET /api/v1/scenarios/{id}/versions: the history, newest first.
    pub async fn versions(&self, id: &str) -> Answer {
        self.api
            .get(&format!("/api/v1/scenarios/{id}/versions"))
            .await
    }

    /// GET /api/v1/scenarios/{id}/versions/{a}/diff/{b}.
    pub async fn diff(&self, id: &str, a: impl Display, b: impl Display) -> Answer {
        self.api
            .get(&format!("/api/v1/scenarios/{id}/versions/{a}/diff/{b}"))
            .await
    }

    /// GET /api/v1/scenarios/diff?a_job=..&b_job=..: the documents two jobs ran.
    pub async fn diff_jobs(&self, a_job: &str, b_job: &str) -> Answer {
        self.api
            .get(&format!(
                "/api/v1/scenarios/diff?a_job={a_job}&b_job={b_job}"
            ))
            .await
    }

    /// GET /api/v1/scenarios/{id}/export.
    pub async fn export(&self, id: &str) -> Answer {
        self.api
            .get(&format!("/api/v1/scenarios/{id}/export"))
            .await
    }

    /// POST /api/v1/scenarios/import, under a new name if `rename` is given.
    pub async fn import(&self, file: &Value, rename: Option<&str>) -> Answer {
        self.api
            .send(reqwest::Method::POST, "/api/v1/scenarios/import", |r| {
                match rename {
                    Some(name) => r.query(&[("rename", name)]),
                    None => r,
                }
                .json(file)
            })
            .await
    }

    /// PUT /api/v1/scenarios/{id}/access: visibility and grants.
    pub async fn set_access(&self, id: &str, body: &Value) -> Answer {
        self.api
            .put_json(&format!("/api/v1/scenarios/{id}/access"), body)
            .await
    }

    /// DELETE /api/v1/scenarios/{id}.
    pub async fn delete(&self, id: &str) -> Answer {
        self.api
            .send(
                reqwest::Method::DELETE,
                &format!("/api/v1/scenarios/{id}"),
                |r| r,
            )
            .await
    }

    /// GET /api/v1/scenarios?{query}.
    pub async fn list(&self, query: &str) -> Answer {
        self.api.get(&with_query("/api/v1/scenarios", query)).await
    }

    /// Every scenario of `GET /api/v1/scenarios?{query}`, in order, `limit` to a page.
    pub async fn list_all(&self, query: &str, limit: usize) -> Vec<Value> {
        self.api.list_all("/api/v1/scenarios", query, limit).await
    }
}

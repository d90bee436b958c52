//! A minimal W3C WebDriver client over reqwest: the handful of commands the browser test
//! needs (navigate, run a script, find, click, type, screenshot, read the browser console).
//! The full clients pull in another HTTP stack and the `webdriver` crate's Unicode tables;
//! these few JSON calls over the client the tests already use are all the test needs.

use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// The key W3C WebDriver uses for element references.
const ELEMENT_KEY: &str = "element-6066-11e4-a52e-4f735466cecf";

/// A `chromedriver` child process on a free local port; killed on drop.
pub struct ChromeDriver {
    child: Child,
    base_url: String,
    http: reqwest::Client,
}

impl ChromeDriver {
    /// Starts `chromedriver` and waits until it reports ready.
    pub async fn start(chromedriver: &Path) -> ChromeDriver {
        let port = {
            let listener = TcpListener::bind("127.0.0.1:0").expect("bind a free port");
            listener.local_addr().expect("its address").port()
        };
        let child = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let driver = ChromeDriver {
            child,
            base_url: format!("http://127.0.0.1:{port}"),
            http: reqwest::Client::builder()
                .timeout(Duration::from_secs(60))
                .build()
                .expect("build an HTTP client"),
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let ready = match driver
                .http
                .get(format!("{}/status", driver.base_url))
                .send()
                .await
            {
                Ok(response) => response
                    .json::<Value>()
                    .await
                    .is_ok_and(|v| v["value"]["ready"] == true),
                Err(_) => false,
            };
            if ready {
                return driver;
            }
            assert!(
                Instant::now() < deadline,
                "chromedriver did not become ready in 30 s"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// A new browser session with `capabilities` (the W3C `alwaysMatch` object).
    pub async fn session(&self, capabilities: Value) -> Session {
        let value = command(
            &self.http,
            reqwest::Method::POST,
            format!("{}/session", self.base_url),
            Some(json!({ "capabilities": { "alwaysMatch": capabilities } })),
        )
        .await
        .unwrap_or_else(|e| panic!("create a browser session: {e}"));
        let id = value["sessionId"].as_str().expect("a session id");
        Session {
            http: self.http.clone(),
            url: format!("{}/session/{id}", self.base_url),
        }
    }
}

impl Drop for ChromeDriver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One browser (a WebDriver session). Call `close` at the end; a leaked session dies with
/// its chromedriver.
pub struct Session {
    http: reqwest::Client,
    url: String,
}

/// A reference to an element of the page.
pub struct Element(String);

/// One entry of the browser's console log (goog:loggingPrefs).
#[derive(Debug)]
pub struct LogEntry {
    pub level: String,
    pub source: String,
    pub message: String,
}

impl Session {
    async fn call(&self, method: reqwest::Method, path: &str, body: Option<Value>) -> Value {
        command(&self.http, method, format!("{}{path}", self.url), body)
            .await
            .unwrap_or_else(|e| panic!("WebDriver {path}: {e}"))
    }

    pub async fn goto(&self, url: &str) {
        self.call(reqwest::Method::POST, "/url", Some(json!({ "url": url })))
            .await;
    }

    /// Runs `script` (a function body; `arguments[i]` are `args`) and returns its result.
    pub async fn execute(&self, script: &str, args: Vec<Value>) -> Value {
        self.call(
            reqwest::Method::POST,
            "/execute/sync",
            Some(json!({ "script": script, "args": args })),
        )
        .await
    }

    /// Polls `script` until it returns something other than `null` or `false`, and returns
    /// that; panics with `what` after `timeout` (a hang guard, not a speed requirement).
    pub async fn wait_for(&self, what: &str, timeout: Duration, script: &str) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let value = self.execute(script, vec![]).await;
            if !(value.is_null() || value == false) {
                return value;
            }
            if Instant::now() > deadline {
                let page = self
                    .execute("return document.body.innerText.slice(0, 2000)", vec![])
                    .await;
                panic!("timed out after {timeout:?} waiting for {what}; the page shows:\n{page}");
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    pub async fn find(&self, css: &str) -> Element {
        let value = self
            .call(
                reqwest::Method::POST,
                "/element",
                Some(json!({ "using": "css selector", "value": css })),
            )
            .await;
        Element(
            value[ELEMENT_KEY]
                .as_str()
                .unwrap_or_else(|| panic!("no element id for {css}: {value}"))
                .to_string(),
        )
    }

    pub async fn click(&self, element: &Element) {
        self.call(
            reqwest::Method::POST,
            &format!("/element/{}/click", element.0),
            Some(json!({})),
        )
        .await;
    }

    /// Replaces the content of an input, as a user selecting it and typing would.
    pub async fn type_into(&self, element: &Element, text: &str) {
        self.call(
            reqwest::Method::POST,
            &format!("/element/{}/clear", element.0),
            Some(json!({})),
        )
        .await;
        self.call(
            reqwest::Method::POST,
            &format!("/element/{}/value", element.0),
            Some(json!({ "text": text })),
        )
        .await;
    }

    /// A PNG of the viewport.
    pub async fn screenshot(&self) -> Vec<u8> {
        use base64::Engine as _;
        let value = self.call(reqwest::Method::GET, "/screenshot", None).await;
        base64::engine::general_purpose::STANDARD
            .decode(value.as_str().expect("base64 PNG"))
            .expect("valid base64")
    }

    /// The console entries since the last call (chromedriver's log endpoint).
    pub async fn browser_log(&self) -> Vec<LogEntry> {
        let value = self
            .call(
                reqwest::Method::POST,
                "/se/log",
                Some(json!({ "type": "browser" })),
            )
            .await;
        value
            .as_array()
            .expect("a list of log entries")
            .iter()
            .map(|e| LogEntry {
                level: e["level"].as_str().unwrap_or_default().to_string(),
                source: e["source"].as_str().unwrap_or_default().to_string(),
                message: e["message"].as_str().unwrap_or_default().to_string(),
            })
            .collect()
    }

    /// Presses the mouse at `from` and releases it at `to`, offsets in CSS pixels from the
    /// element's centre, moving in between as a hand would (WebDriver actions).
    pub async fn drag(&self, element: &Element, from: (i64, i64), to: (i64, i64)) {
        let origin = json!({ ELEMENT_KEY: element.0 });
        let step = |t: f64, ms: u64| {
            json!({ "type": "pointerMove", "duration": ms, "origin": origin,
                "x": from.0 + ((to.0 - from.0) as f64 * t) as i64,
                "y": from.1 + ((to.1 - from.1) as f64 * t) as i64 })
        };
        let actions = json!({ "actions": [{
            "type": "pointer", "id": "mouse", "parameters": { "pointerType": "mouse" },
            "actions": [
                step(0.0, 0),
                { "type": "pointerDown", "button": 0 },
                step(0.5, 50),
                step(1.0, 50),
                { "type": "pointerUp", "button": 0 },
            ],
        }]});
        self.call(reqwest::Method::POST, "/actions", Some(actions))
            .await;
        self.call(reqwest::Method::DELETE, "/actions", None).await;
    }

    pub async fn close(self) {
        self.call(reqwest::Method::DELETE, "", None).await;
    }
}

/// One WebDriver command: the `value` of the answer, or the driver's error message.
async fn command(
    http: &reqwest::Client,
    method: reqwest::Method,
    url: String,
    body: Option<Value>,
) -> Result<Value, String> {
    let mut request = http.request(method, &url);
    if let Some(body) = body {
        request = request.json(&body);
    }
    let response = request.send().await.map_err(|e| e.to_string())?;
    let status = response.status();
    let mut answer: Value = response.json().await.map_err(|e| e.to_string())?;
    if !status.is_success() {
        return Err(format!(
            "{status}: {} — {}",
            answer["value"]["error"], answer["value"]["message"]
        ));
    }
    Ok(answer["value"].take())
}

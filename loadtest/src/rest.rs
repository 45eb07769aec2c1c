//! REST target: `POST` of one body to a path of a checked loopback endpoint, over pooled
//! HTTP/1.1 keep-alive connections; the answer is read to its end before the request counts
//! as done.

use crate::endpoint::Endpoint;
use crate::payload::Payload;
use crate::target::{Outcome, Target};
use bytes::Bytes;
use http_body_util::{BodyExt, Full};
use hyper::header::{CONTENT_TYPE, HOST, HeaderValue};
use hyper::{Method, Request, Uri};
use hyper_util::client::legacy::Client;
use hyper_util::client::legacy::connect::HttpConnector;
use hyper_util::rt::TokioExecutor;

/// POSTs the same payload on every call.
#[derive(Debug, Clone)]
pub struct RestTarget {
    client: Client<HttpConnector, Full<Bytes>>,
    uri: Uri,
    host: HeaderValue,
    content_type: HeaderValue,
    body: Bytes,
}

impl RestTarget {
    /// A target posting `payload` to `path` (e.g. `/v1/complete`) on `endpoint`.
    pub fn new(
        endpoint: &Endpoint,
        path: &str,
        payload: Payload,
    ) -> Result<Self, crate::LoadError> {
        let bad = |reason: String| crate::LoadError::BadTarget {
            url: format!("http://{}{path}", endpoint.authority),
            reason,
        };
        let uri = format!("http://{}{path}", endpoint.addr)
            .parse()
            .map_err(|e| bad(format!("bad path: {e}")))?;
        let header = |v: &str| HeaderValue::from_str(v).map_err(|e| bad(e.to_string()));
        let mut connector = HttpConnector::new();
        connector.set_nodelay(true);
        Ok(Self {
            client: Client::builder(TokioExecutor::new()).build(connector),
            uri,
            host: header(&endpoint.authority)?,
            content_type: header(&payload.content_type)?,
            body: payload.body,
        })
    }
}

impl Target for RestTarget {
    async fn send(&self) -> Outcome {
        let mut request = Request::new(Full::new(self.body.clone()));
        *request.method_mut() = Method::POST;
        *request.uri_mut() = self.uri.clone();
        request.headers_mut().insert(HOST, self.host.clone());
        request
            .headers_mut()
            .insert(CONTENT_TYPE, self.content_type.clone());
        match self.client.request(request).await {
            Ok(response) => {
                let status = response.status().as_u16();
                match response.into_body().collect().await {
                    Ok(_) => Outcome::http(status),
                    Err(_) => Outcome::failed("transport"),
                }
            }
            Err(e) if e.is_connect() => Outcome::failed("connect"),
            Err(_) => Outcome::failed("transport"),
        }
    }
}

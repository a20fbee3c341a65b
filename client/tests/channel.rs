//! The command channel's per-call answer timeout against an in-process server that takes the
//! request and never answers: the exact "busy" error (exit 1) while the server port is there,
//! "did not answer ... is it running?" (exit 3) once it is gone.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::time::Duration;

use iceoryx2::prelude::*;
use tdcim_client::channel::Daemon;
use tdcim_client::exit::{EXIT_FAILURE, EXIT_UNREACHABLE, exit_code_of};
use tdcim_shm_types::*;

#[test]
fn an_unanswered_call_fails_after_its_own_timeout_with_the_exact_error() {
    set_log_level(LogLevel::Error);
    let instance = format!("chan{}", std::process::id());
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = service_name(&instance, CONTROL_SERVICE).unwrap();
    let name: ServiceName = name.as_str().try_into().unwrap();
    let service = node
        .service_builder(&name)
        .request_response::<ClientRequest, ClientResponse>()
        .open_or_create()
        .unwrap();
    let server = service.server_builder().create().unwrap();
    // The connect timeout is long; the call's own one is what counts.
    let mut daemon = Daemon::connect(&instance, Duration::from_secs(600)).unwrap();
    let request = ClientRequest::new(RequestKind::Status, 0, 0);
    let error = daemon
        .call_within(request, Duration::from_millis(100))
        .unwrap_err();
    assert_eq!(
        format!("{error:#}"),
        format!(
            "tdcimd (instance `{instance}`) is busy: it did not answer status within 0.1 s; \
             retry, or allow longer with --timeout-ms"
        )
    );
    assert_eq!(exit_code_of(&error), EXIT_FAILURE);
    // The server took the request and never answered it.
    assert!(server.receive().unwrap().is_some());

    drop(server);
    let error = daemon
        .call_within(request, Duration::from_millis(300))
        .unwrap_err();
    assert_eq!(
        format!("{error:#}"),
        format!(
            "tdcimd (instance `{instance}`) did not answer status within 0.3 s; is it running? \
             (`systemctl status tdcimd`, or start it)"
        )
    );
    assert_eq!(exit_code_of(&error), EXIT_UNREACHABLE);
}

//! SIGHUP's reload, in-process: a bad file is rejected and the old stations kept; a good one
//! replaces them; connected clients stay connected throughout.

use serde_json::json;

use crate::daemon::{Client, both_legs, loopback, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reload_swaps_stations_keeps_clients_and_rejects_bad_files() {
    let text = loopback(&both_legs().0.config_text);
    let d = start(&text).await;
    let mut c = Client::connect(d.api).await;
    c.result("subscribe", json!({"topics": ["status"]})).await;
    let dir = std::env::temp_dir().join(format!("dockd-reload-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("dockd.toml");

    std::fs::write(&path, text.replace("[codes]", "[codez]")).unwrap();
    let err = d.reloader.reload_from(&path).await.unwrap_err();
    assert!(
        err.to_string().contains("codez"),
        "the error names the bad key: {err}"
    );
    let s = c.result("status", json!({})).await;
    assert_eq!(s["stations"], json!(["AS1"]), "old stations kept: {s}");
    assert_eq!(s["api"]["reload_failures"], json!(1));

    std::fs::write(&path, text.replace("name = \"AS1\"", "name = \"AS7\"")).unwrap();
    d.reloader.reload_from(&path).await.unwrap();
    let s = c.result("status", json!({})).await;
    assert_eq!(s["stations"], json!(["AS7"]), "{s}");
    assert_eq!(s["api"]["reloads"], json!(1));
    assert_eq!(s["api"]["clients"], json!(1), "the client stayed connected");
    // Subscribers to `status` hear of the reload without asking.
    let mut heard = false;
    for _ in 0..50 {
        let v = c.line().await;
        if v["method"] == "status" && v["params"]["api"]["reloads"] == json!(1) {
            assert_eq!(v["params"]["stations"], json!(["AS7"]));
            heard = true;
            break;
        }
    }
    assert!(heard, "a status notification followed the reload");
    c.auth(&d.secret).await;
    let v = c.call("reset", json!({"station": "AS1"})).await;
    assert_eq!(v["error"]["code"], json!(-32000), "{v}");
    c.result("reset", json!({"station": "AS7"})).await;
    std::fs::remove_dir_all(&dir).ok();
    d.stop().await;
}

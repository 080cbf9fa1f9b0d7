//! The independent peer of collocate's ROS 2 tests (see Cargo.toml).
//!
//! `peer hashes`: the RIHS01 hashes oxidros computes for the types (from the structs below);
//! `peer subscribe TOPIC COUNT SECONDS`: print each JointTrajectory heard, one JSON line each;
//! `peer call SERVICE FILE FORMAT SECONDS`: call PlanJointTrajectory with FILE's text, print the response.
//! The router comes from ZENOH_SESSION_CONFIG_URI, the domain from ROS_DOMAIN_ID (oxidros reads both).
#![allow(non_camel_case_types)]

use std::time::Duration;

use oxidros_msg::common_interfaces::sensor_msgs::msg::JointState;
use oxidros_msg::common_interfaces::trajectory_msgs::msg::JointTrajectory;
use oxidros_msg::msg::RosString;
use oxidros_zenoh::{Context, DurabilityPolicy, Profile};
use ros2_types::{ServiceMsg, TypeSupport};

// collocate_interfaces/srv/PlanJointTrajectory, field for field as ros2/collocate_interfaces/srv/PlanJointTrajectory.srv
#[repr(C)]
#[derive(Debug, ros2_types::Ros2Msg, ros2_types::TypeDescription, serde::Serialize, serde::Deserialize)]
#[ros2(package = "collocate_interfaces", interface_type = "srv")]
#[serde(crate = "ros2_types::serde")]
pub struct PlanJointTrajectory_Request {
    pub problem: RosString<0>,
    pub format: RosString<0>,
    pub start_state: JointState,
    pub deadline: f64,
}

#[repr(C)]
#[derive(Debug, ros2_types::Ros2Msg, ros2_types::TypeDescription, serde::Serialize, serde::Deserialize)]
#[ros2(package = "collocate_interfaces", interface_type = "srv")]
#[serde(crate = "ros2_types::serde")]
pub struct PlanJointTrajectory_Response {
    pub status: RosString<0>,
    pub success: bool,
    pub message: RosString<0>,
    pub field: RosString<0>,
    pub retryable: bool,
    pub trajectory: JointTrajectory,
    pub verified: bool,
    pub max_relative_defect: f64,
    pub defect_tol: f64,
    pub max_limit_violation: f64,
    pub final_time: f64,
    pub objective: f64,
    pub request_id: RosString<0>,
}

// The Ros2Msg derive of an interface_type = "srv" pair also makes the service type PlanJointTrajectory
// (ros2_types::ServiceMsg: its type name and hash).

type Failure = Box<dyn std::error::Error + Send + Sync>;

fn arg(args: &[String], i: usize, what: &str) -> Result<String, Failure> {
    args.get(i).cloned().ok_or_else(|| format!("missing argument {i}: {what}").into())
}

#[tokio::main]
async fn main() -> Result<(), Failure> {
    let args: Vec<String> = std::env::args().collect();
    let command = arg(&args, 1, "hashes | subscribe | call")?;
    if command == "hashes" {
        let out = serde_json::json!({
            "collocate_interfaces/srv/PlanJointTrajectory": <PlanJointTrajectory as ServiceMsg>::type_hash()?,
            "collocate_interfaces/srv/PlanJointTrajectory_Request": <PlanJointTrajectory_Request as TypeSupport>::type_hash()?,
            "collocate_interfaces/srv/PlanJointTrajectory_Response": <PlanJointTrajectory_Response as TypeSupport>::type_hash()?,
            "trajectory_msgs/msg/JointTrajectory": <JointTrajectory as TypeSupport>::type_hash()?,
        });
        println!("{out}");
        return Ok(());
    }
    let ctx = Context::new()?;
    let node = ctx.z_create_node("collocate_peer", None)?;
    if command == "subscribe" {
        let topic = arg(&args, 2, "topic")?;
        let count: usize = arg(&args, 3, "count")?.parse()?;
        let seconds: u64 = arg(&args, 4, "seconds")?.parse()?;
        // TRANSIENT_LOCAL: oxidros-zenoh 0.5.9 asks a VOLATILE subscription for a history of 0 samples,
        // which zenoh-ext 1.10 refuses; a transient-local one hears a volatile publisher all the same.
        let qos = Profile { durability: DurabilityPolicy::TransientLocal, ..Profile::default() };
        let mut subscriber = node.z_create_subscriber::<JointTrajectory>(&topic, Some(qos))?;
        println!("{}", serde_json::json!({"ready": true}));
        for _ in 0..count {
            let message = tokio::time::timeout(Duration::from_secs(seconds), subscriber.z_recv()).await??;
            let line = serde_json::json!({"trajectory": &*message, "sequence": message.info.sequence_number,
                                          "gid": message.info.writer_gid.to_vec()});
            println!("{line}");
        }
        return Ok(());
    }
    if command == "call" {
        let service = arg(&args, 2, "service")?;
        let text = std::fs::read_to_string(arg(&args, 3, "problem file")?)?;
        let format = arg(&args, 4, "format")?;
        let seconds: u64 = arg(&args, 5, "seconds")?.parse()?;
        let mut client = node.z_create_client::<PlanJointTrajectory>(&service, None)?;
        let waited = tokio::time::timeout(Duration::from_secs(seconds), async {
            while !client.z_is_service_available() {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
        .await;
        if waited.is_err() {
            return Err(format!("service {service} not seen in {seconds} s").into());
        }
        let request = PlanJointTrajectory_Request {
            problem: RosString::new(&text).ok_or("problem text")?,
            format: RosString::new(&format).ok_or("format")?,
            start_state: JointState::default(),
            deadline: 0.0,
        };
        let response = tokio::time::timeout(Duration::from_secs(seconds), client.z_call(&request)).await??;
        println!("{}", serde_json::json!({"response": &*response, "sequence": response.info.sequence_number}));
        return Ok(());
    }
    Err(format!("unknown command {command}").into())
}

#pragma once

#include "CoreMinimal.h"
#include "Components/ActorComponent.h"
#include "HAL/CriticalSection.h"
#include "RsmtRigMath.h"
#include "RsmtCharacterComponent.generated.h"

class URsmtSubsystem;
class USkeletalMeshComponent;

USTRUCT(BlueprintType)
struct FRsmtBonePair
{
	GENERATED_BODY()
	/// A joint of the model (`rsmt info` lists them).
	UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "rsmt")
	FString ModelJoint;
	/// The bone of the mesh's skeleton it drives.
	UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "rsmt")
	FName Bone;
};

/// What the anim node needs of one frame, copied under a lock on the game thread.
struct FRsmtPoseSnapshot
{
	std::vector<float> Pose;
	TArray<int32> Parents;
	TArray<bool> Driven;
	int32 Hips = INDEX_NONE;
	/// The mesh component's transform relative to the actor (MeshInActor).
	FTransform MeshRelative;
	bool bValid = false;
};

/// Drives the owner's skeletal mesh with rsmt: reads the mesh's reference skeleton as the rig
/// (names, parents, rest transforms in actor space), creates a retargeted character in the
/// world's URsmtSubsystem once its model has loaded, applies root motion to the actor each tick,
/// and hands the pose to the "rsmt Pose" AnimGraph node (FAnimNode_RsmtPose) in the mesh's Anim
/// Blueprint. The mesh ticks after this component, so the node gets this frame's pose.
///
/// Actor space is rsmt's Unreal convention: +X front, +Z up, centimetres. The mesh must face the
/// actor's +X in the viewport: a Character Blueprint's mesh usually has a -90° yaw for that (the
/// UE Mannequin asset faces +Y), which the rig takes in with the mesh's transform relative to the
/// actor; a mesh asset that faces +X needs none.
UCLASS(ClassGroup = (Animation), meta = (BlueprintSpawnableComponent))
class RSMT_API URsmtCharacterComponent : public UActorComponent
{
	GENERATED_BODY()

public:
	URsmtCharacterComponent();

	/// A built-in start clip of the model; empty for its first.
	UPROPERTY(EditAnywhere, BlueprintReadOnly, Category = "rsmt")
	FString StartClip;
	/// A built-in style; empty for the model's first.
	UPROPERTY(EditAnywhere, BlueprintReadOnly, Category = "rsmt")
	FString Style;
	UPROPERTY(EditAnywhere, BlueprintReadOnly, Category = "rsmt")
	int64 Seed = 0;
	/// Move the actor with the character's root (else it animates in place).
	UPROPERTY(EditAnywhere, BlueprintReadOnly, Category = "rsmt")
	bool bApplyRootMotion = true;
	/// Pairs that override the automatic bone matching (Mixamo, UE Mannequin and humanoid names
	/// are matched by themselves).
	UPROPERTY(EditAnywhere, BlueprintReadOnly, Category = "rsmt")
	TArray<FRsmtBonePair> Pairs;
	/// The model posture the mesh's reference pose is matched against, which sets each bone's
	/// roll: 0 picks the nearer, 1 the model standing (a T- or A-pose), 2 the model skeleton's
	/// rest (a mesh made from the model's own skeleton). RSMT_REFERENCE_* in rsmt.h.
	UPROPERTY(EditAnywhere, BlueprintReadOnly, Category = "rsmt", meta = (ClampMin = "0", ClampMax = "2"))
	int32 RestReference = 0;

	/// Plans a transition to stand at WorldLocation facing WorldYawDegrees in Seconds.
	UFUNCTION(BlueprintCallable, Category = "rsmt")
	bool MoveTo(FVector WorldLocation, float WorldYawDegrees, float Seconds);
	/// Attaches a built-in style by name.
	UFUNCTION(BlueprintCallable, Category = "rsmt")
	bool SetStyle(const FString& StyleName);

	/// Copies the latest pose for the anim node (any thread).
	void Snapshot(FRsmtPoseSnapshot& Out) const;
	/// Creates the character (URsmtSubsystem calls it once the model has loaded).
	void StartCharacter();
	void Detach();

protected:
	virtual void BeginPlay() override;
	virtual void EndPlay(const EEndPlayReason::Type Reason) override;
	virtual void TickComponent(float DeltaTime, ELevelTick TickType, FActorComponentTickFunction* ThisTickFunction) override;

private:
	bool BuildRig(rsmt::Rig& Rig) const;
	/// The mesh component's transform relative to the actor's: right whether the mesh is the
	/// root, its child, or deeper.
	FTransform MeshInActor() const;

	UPROPERTY()
	TObjectPtr<URsmtSubsystem> World;
	UPROPERTY()
	TObjectPtr<USkeletalMeshComponent> Mesh;
	rsmt::Retarget Retarget;
	rsmt::Character Character;
	rsmt::ue::RootFrame Frame;
	bool bAligned = false;
	std::vector<float> Pose;
	mutable FCriticalSection Lock;
	FRsmtPoseSnapshot Shared;
};
